"""The render stage: a mocap clip into a synthetic calibrated video with ground truth.

The person is the body model of paper §3 (ten tapered cylinders on the DeepMimic
skeleton, :mod:`stages.render_person`) in a cluttered room (:mod:`stages.render_scene`),
seen by a calibrated camera. This module holds what a sequence needs besides the
pixels: the motion (clip loops, frame-rate resampling), the default camera, the
ground truth (markers, their projections and visibility, the true 2D part states X,
the discrete view), and :class:`SequenceRenderer`, which produces the frames.
Pure numpy/OpenCV, no file I/O (that is ``monopose_cli.render_job``).

Conventions: world Y up, floor y = 0, metres; OpenCV camera; images BGR uint8.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Iterator

import numpy as np

from .body import quaternion as quat
from .body.camera import Camera, orbit_camera
from .body.skeleton import (GAMMA, JOINTS, MARKER_NAMES, N_PARTS, PART_AXES, PART_RADII,
                            XI, forward_kinematics, theta_slice)
from .body.state2d import states_from_pose
from .errors import ConfigError
from .render_person import (BODIES, PART_CLOTHING, PersonLayer, body_ends, body_outline,
                            cylinder_entry, cylinder_outline, pixel_windows,
                            rasterise_person)
from .render_scene import (Illumination, SensorNoise, apply_gain, build_scene,
                           draw_distractors, make_distractors, optics_blur, pixel_rays)

N_VIEWS = 8
#: Unit vector towards the light that shades the person (world: above, a little to
#: the front-left of a person facing +x).
LIGHT = np.array([0.35, 1.0, -0.3]) / np.linalg.norm([0.35, 1.0, -0.3])
#: The default camera's focal length at 480 rows (a person is ~200 px tall at 5 m).
FOCAL_AT_480 = 600.0


# ---------------------------------------------------------------------- options
def _rgb(value: object, name: str) -> tuple:
    v = tuple(value) if isinstance(value, (tuple, list, np.ndarray)) else ()
    if len(v) != 3 or not all(isinstance(c, (int, np.integer)) and 0 <= c <= 255
                              for c in v):
        raise ConfigError(f"{name}: expected three integers 0..255 (R,G,B), got {value!r}")
    return tuple(int(c) for c in v)


@dataclass(frozen=True)
class RenderConfig:
    """Options of a rendered sequence (the image size comes from the camera).

    Each field ``name`` is the CLI option ``--name`` (underscores as dashes), and
    errors name it so.

    Attributes
    ----------
    shirt, trousers, skin : tuple of 3 int
        Clothing colours, RGB 0..255: a short-sleeved shirt (torso, upper arms),
        trousers (thighs, shins), skin (head, forearms).
    noise_sigma : float
        Sensor noise, grey levels (standard deviation).
    blur_sigma : float
        The optics' point-spread function, pixels (0: none).
    illumination : bool
        Slow illumination change over the video.
    distractors : bool
        Moving objects (a ball, a pedestrian) behind the person.
    clutter : bool
        Furniture boxes and wall items (posters, door, window, bookcase).
    seed : int
        Same seed, same video (every random choice derives from it).
    jpeg_quality : int
        MJPG quality of video.avi, 1..100.
    body : {"cylinders", "capsules"}
        The person's shape: the model's tapered cylinders, or capsules (each cylinder
        with a sphere on either end), to test the pipeline on a body unlike its model.
    girth : float
        The body's radii times this (0.5..2).
    shadow : float
        Darkening of the person's cast shadow on the floor, 0 (none) .. 1 (black),
        from the light that shades the person; the background plate has none.
    """

    shirt: tuple = (180, 45, 40)
    trousers: tuple = (40, 55, 105)
    skin: tuple = (225, 175, 140)
    noise_sigma: float = 2.0
    blur_sigma: float = 0.6
    illumination: bool = False
    distractors: bool = False
    clutter: bool = True
    seed: int = 0
    jpeg_quality: int = 95
    body: str = "cylinders"
    girth: float = 1.0
    shadow: float = 0.0

    def __post_init__(self):
        for name in ("shirt", "trousers", "skin"):
            object.__setattr__(self, name, _rgb(getattr(self, name), f"--{name}"))
        for name, lo, hi in (("noise_sigma", 0, 50), ("blur_sigma", 0, 50),
                             ("girth", 0.5, 2.0), ("shadow", 0.0, 1.0)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
                raise ConfigError(f"--{name.replace('_', '-')}: must be in [{lo:g}, {hi:g}], "
                                  f"got {v!r}")
        if not (isinstance(self.jpeg_quality, (int, np.integer)) and
                1 <= self.jpeg_quality <= 100):
            raise ConfigError(f"--jpeg-quality: must be an integer 1..100, got "
                              f"{self.jpeg_quality!r}")
        if not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ConfigError(f"--seed: must be a non-negative integer, got {self.seed!r}")
        if self.body not in BODIES:
            raise ConfigError(f"--body: must be one of {', '.join(BODIES)}, got {self.body!r}")

    def to_dict(self) -> dict:
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v)
                for f in fields(self)}

    def bgr(self, name: str) -> np.ndarray:
        """Colour ``name`` as BGR floats (3,)."""
        return np.array(getattr(self, name)[::-1], float)


# ---------------------------------------------------------------------- motion
def heading(Y: np.ndarray) -> np.ndarray:
    """Yaw (T,) of the root: the angle about world +Y of its local +x axis (the
    facing direction) projected on the ground, atan2(-f_z, f_x); 0 faces +x."""
    f = quat.to_matrix(Y[:, GAMMA])[:, :, 0]
    return np.arctan2(-f[:, 2], f[:, 0])


def _yaw_matrix(psi: float) -> np.ndarray:
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _heading_frames(Y: np.ndarray) -> np.ndarray:
    """Ground frames H_i (T, 4, 4): yaw of the root and its ground position."""
    psi = heading(Y)
    H = np.tile(np.eye(4), (len(Y), 1, 1))
    for i, p in enumerate(psi):
        H[i, :3, :3] = _yaw_matrix(p)
    H[:, 0, 3], H[:, 2, 3] = Y[:, 0], Y[:, 2]
    return H


def loop_clip(Y: np.ndarray, loops: int) -> np.ndarray:
    """Repeat a wrap clip ``loops`` times, continuing its root motion.

    Cycle k is the clip moved by G^k, a rotation about world +Y and a ground
    translation: G = H_T H_0^-1, where H_i is the ground frame (yaw, ground
    position) of the root at frame i and H_T = H_{T-1} H_{T-2}^-1 H_{T-1} extrapolates
    the last frame by one more step, so the next cycle starts one step after the
    last frame (root translation accumulates, yaw stays continuous). Joint rotations
    repeat unchanged. No frame is dropped: the result has ``loops * T`` frames.

    Parameters
    ----------
    Y : ndarray of shape (T, 47)
    loops : int, >= 1
    """
    if loops <= 1:
        return np.array(Y, dtype=float, copy=True)
    H = _heading_frames(Y)
    step = np.linalg.inv(H[-2]) @ H[-1] if len(Y) > 1 else np.eye(4)
    G = H[-1] @ step @ np.linalg.inv(H[0])
    yaw = math.atan2(G[0, 2], G[0, 0])          # G[:3, :3] = Ry(yaw)
    out, Gk = [], np.eye(4)
    for k in range(loops):
        Yk = np.array(Y, dtype=float, copy=True)
        Yk[:, XI] = Y[:, XI] @ Gk[:3, :3].T + Gk[:3, 3]
        qk = np.array([math.cos(k * yaw / 2), 0.0, math.sin(k * yaw / 2), 0.0])
        Yk[:, GAMMA] = quat.align_signs(quat.multiply(qk, Y[:, GAMMA]))
        out.append(Yk)
        Gk = G @ Gk
    return np.concatenate(out)


def resample(Y: np.ndarray, fps: float, new_fps: float) -> np.ndarray:
    """The motion at ``new_fps`` over the same span: positions linearly, rotations
    by quaternion slerp. Frame j is at time j / new_fps, up to the last frame's time.

    Parameters
    ----------
    Y : ndarray of shape (T, 47) at ``fps``

    Returns
    -------
    ndarray of shape (T', 47), T' = floor((T - 1) new_fps / fps) + 1
    """
    if abs(new_fps - fps) < 1e-9 * fps or len(Y) < 2:
        return np.array(Y, dtype=float, copy=True)
    times = np.arange(len(Y)) / fps
    n = int(math.floor((len(Y) - 1) * new_fps / fps + 1e-9)) + 1
    new = np.arange(n) / new_fps
    out = np.empty((n, Y.shape[1]))
    for j in range(3):
        out[:, j] = np.interp(new, times, Y[:, j])
    out[:, GAMMA] = quat.slerp(times, Y[:, GAMMA], new)
    for joint in JOINTS:
        out[:, theta_slice(joint)] = quat.slerp(times, Y[:, theta_slice(joint)], new)
    return out


def walking_yaw(Y: np.ndarray, min_travel: float = 0.25) -> float:
    """The clip's mean walking direction: the yaw (about +Y, 0 = world +x) of the
    root's net ground displacement, or 0 (world +x) if it moves less than
    ``min_travel`` metres."""
    d = Y[-1, [0, 2]] - Y[0, [0, 2]]
    if np.linalg.norm(d) < min_travel:
        return 0.0
    return float(math.atan2(-d[1], d[0]))


# ---------------------------------------------------------------------- camera
def default_camera(Y: np.ndarray, azimuth: float = 45.0, elevation: float = 10.0,
                   distance: float = 5.0, width: int = 640, height: int = 480,
                   focal: float | None = None) -> Camera:
    """A camera placed relative to the clip's path, looking at the mean root position.

    ``azimuth`` (degrees) turns about world +Y from the mean walking direction
    (:func:`walking_yaw`): 0 puts the camera ahead of the walker (frontal view), 90
    on the walker's left, 180 behind, 270 on the right. ``elevation`` is above the
    horizontal, ``distance`` in metres; the focal length defaults to 600 px per 480
    rows, so a person is about 200 px tall at 5 m.
    """
    target = Y[:, XI].mean(axis=0)
    focal = FOCAL_AT_480 * height / 480.0 if focal is None else focal
    return orbit_camera(target, math.degrees(walking_yaw(Y)) + azimuth, elevation,
                        distance, width, height, focal)


@dataclass(frozen=True)
class Framing:
    """How much of the person each frame shows.

    Attributes
    ----------
    any_in_view : ndarray of bool, shape (T,)
        Some part of the person projects into the image.
    all_in_view : ndarray of bool, shape (T,)
        The whole person projects into the image (and lies in front of the camera).
    """

    any_in_view: np.ndarray
    all_in_view: np.ndarray


def framing(points: np.ndarray, camera: Camera) -> Framing:
    """Framing of FK points (T, 16, 3), from the projected cap circles of the parts."""
    outline = cylinder_outline(body_ends(points)).reshape(len(points), -1, 3)
    z = camera.to_camera(outline)[..., 2]
    uv = camera.project(outline)
    ok = (z > 1e-3) & np.all(np.isfinite(uv), axis=-1)
    inside = ok & (uv[..., 0] >= -0.5) & (uv[..., 0] < camera.width - 0.5) & \
        (uv[..., 1] >= -0.5) & (uv[..., 1] < camera.height - 0.5)
    # any part in view: the box of its projected points in front meets the image
    parts = np.moveaxis(uv.reshape(len(points), N_PARTS, -1, 2), -1, 0)   # (2, T, P, M)
    okp = ok.reshape(len(points), N_PARTS, -1)
    lo = np.where(okp, parts, np.inf).min(axis=-1)
    hi = np.where(okp, parts, -np.inf).max(axis=-1)
    meets = (hi[0] >= -0.5) & (lo[0] < camera.width - 0.5) & (hi[1] >= -0.5) & \
        (lo[1] < camera.height - 0.5) & okp.any(axis=-1)
    return Framing(any_in_view=meets.any(axis=1), all_in_view=inside.all(axis=1))


# ---------------------------------------------------------------------- ground truth
#: own[m, p]: part p is attached to marker m (m is an end of p's axis).
_OWN = np.array([[m in axes for axes in PART_AXES] for m in MARKER_NAMES])


def _contains(P: np.ndarray, ends: np.ndarray, radii: np.ndarray, tol: float) -> np.ndarray:
    """Whether points P (..., M, 3) lie in the parts (..., P, 2, 3), within ``tol``:
    bool (..., M, P)."""
    A, B = ends[..., None, :, 0, :], ends[..., None, :, 1, :]
    axis = B - A
    L = np.linalg.norm(axis, axis=-1)
    w = axis / L[..., None]
    rel = P[..., :, None, :] - A
    s = np.einsum("...i,...i->...", rel, w)
    perp = np.linalg.norm(rel - s[..., None] * w, axis=-1)
    r = radii[:, 0] + (radii[:, 1] - radii[:, 0]) * np.clip(s / L, 0, 1)
    return (s >= -tol) & (s <= L + tol) & (perp <= r + tol)


def own_parts(points: np.ndarray, radii: np.ndarray = PART_RADII,
              tol: float = 1e-3) -> np.ndarray:
    """The parts each marker belongs to: it is an end of their axis or lies inside
    them (within ``tol`` metres). FK points (T, 16, 3) -> bool (T, 15, P)."""
    return _OWN[None] | _contains(points[:, :15], body_ends(points), radii, tol)


def marker_visibility(points: np.ndarray, camera: Camera, radii: np.ndarray = PART_RADII,
                      tol: float = 1e-4) -> np.ndarray:
    """Which markers are visible: in the image and not hidden by another body part.

    Each marker's exact ray is cast against the ten cylinders. The marker's own
    parts are those it is an axis end of or lies inside; it is visible when the
    first surface on its ray belongs to an own part, i.e. no other part's surface
    lies more than ``tol`` metres in front of the nearest own-part surface (which is
    at most the marker's own depth).

    Parameters
    ----------
    points : ndarray of shape (T, 16, 3)
        FK points (world).

    Returns
    -------
    ndarray of bool, shape (T, 15)
    """
    markers = points[:, :15]
    ends = body_ends(points)                                   # (T, P, 2, 3)
    own = own_parts(points, radii)                             # (T, 15, P)
    Pc = camera.to_camera(markers)
    z = Pc[..., 2]
    d = Pc / np.where(z > 1e-6, z, 1.0)[..., None]
    ec = camera.to_camera(ends)
    t, _ = cylinder_entry(d[:, :, None, :], ec[:, None, :, 0], ec[:, None, :, 1],
                          radii[:, 0], radii[:, 1])            # (T, 15, P)
    t_own = np.minimum(np.where(own, t, np.inf).min(axis=-1), z)
    t_other = np.where(own, np.inf, t).min(axis=-1)
    uv = camera.project(markers)
    in_image = np.all(np.isfinite(uv), axis=-1) & (uv[..., 0] >= -0.5) & \
        (uv[..., 0] < camera.width - 0.5) & (uv[..., 1] >= -0.5) & \
        (uv[..., 1] < camera.height - 0.5)
    return (z > 1e-6) & in_image & (t_other >= t_own - tol)


def view_indices(Y: np.ndarray, camera: Camera) -> np.ndarray:
    """The discrete view (T,) int, 0..7, of the body relative to the camera.

    The relative azimuth is the angle, about world +Y, of the body's facing
    direction (the root's local +x axis projected on the ground) measured from the
    ground direction from the person (root) to the camera; angles of ground
    vectors v are atan2(-v_z, v_x). view = round(relative azimuth / 45 deg) mod 8:
    0 the person faces the camera, 2 the camera sees the person's right side, 4 the
    back, 6 the left side.
    """
    psi = heading(Y)
    c = camera.centre[[0, 2]] - Y[:, [0, 2]]
    alpha = np.arctan2(-c[:, 1], c[:, 0])
    rel = psi - alpha
    return (np.round(rel / (2 * np.pi / N_VIEWS)).astype(int) % N_VIEWS)


@dataclass(frozen=True)
class Truth:
    """Ground truth of a rendered sequence (FORMATS.md truth file, in metres here).

    Attributes
    ----------
    markers : ndarray of shape (T, 15, 3)
        World positions of the 15 markers, metres.
    markers2d : ndarray of shape (T, 15, 2)
        Their projections, pixels.
    visible : ndarray of bool, shape (T, 15)
        In the image and not hidden by another body part.
    X : ndarray of shape (T, 10, 5)
        The true 2D part states (paper §3).
    view : ndarray of int, shape (T,)
        The discrete view 0..7 (:func:`view_indices`).
    pose : ndarray of shape (T, 47)
        The pose vectors Y.
    """

    markers: np.ndarray
    markers2d: np.ndarray
    visible: np.ndarray
    X: np.ndarray
    view: np.ndarray
    pose: np.ndarray


def ground_truth(Y: np.ndarray, camera: Camera) -> Truth:
    """The ground truth of poses Y (T, 47) seen by ``camera``."""
    points = forward_kinematics(Y).points
    markers = points[:, :15]
    return Truth(markers=markers, markers2d=camera.project(markers),
                 visible=marker_visibility(points, camera), X=states_from_pose(Y, camera),
                 view=view_indices(Y, camera), pose=np.asarray(Y, float))


# ---------------------------------------------------------------------- frames
@dataclass
class Frame:
    """One rendered frame.

    Attributes
    ----------
    image : ndarray of uint8, shape (H, W, 3)
        BGR, as written to the video.
    person : PersonLayer
        The person's z-buffer (depth, part index, colour) in its window; pixels the
        scene hides have part -1.
    """

    image: np.ndarray
    person: PersonLayer

    def person_mask(self) -> np.ndarray:
        """Pixels (H, W) bool that show the person."""
        H, W = self.image.shape[:2]
        return self.person.full_part_map(H, W) >= 0


class SequenceRenderer:
    """Renders the frames of poses Y seen by a camera.

    Frame i: the empty scene, the distractors at time i / fps, the ten cylinders
    ray cast into a z-buffer and composited where nearer than the scene, the
    illumination gain, the optics blur, then sensor noise. Frame i's random numbers
    come from its own generator, seeded by (seed, i): the frames do not depend on
    the order they are rendered in.

    Parameters
    ----------
    Y : ndarray of shape (T, 47)
    camera : Camera
    fps : float
        Frame rate (for the distractors' and the light's motion).
    config : RenderConfig
    """

    def __init__(self, Y: np.ndarray, camera: Camera, fps: float,
                 config: RenderConfig = RenderConfig()):
        self.Y, self.camera, self.fps, self.config = np.asarray(Y, float), camera, fps, config
        H, W = camera.height, camera.width
        self.points = forward_kinematics(self.Y).points                   # (T, 16, 3)
        self.ends = body_ends(self.points)                                # (T, P, 2, 3)
        self.radii = PART_RADII * config.girth                            # (P, 2)
        self.windows = pixel_windows(body_outline(self.ends, self.radii, config.body),
                                     camera)                              # (T, P, 4)
        self.rays = pixel_rays(camera)                                    # (H, W, 3)
        self.colours = np.array([config.bgr(c) for c in PART_CLOTHING])   # (P, 3)
        self.light = camera.R @ LIGHT
        seq = np.random.SeedSequence(config.seed)
        scene_rng, extra_rng, noise_rng = (np.random.default_rng(s) for s in seq.spawn(3))
        self.scene = build_scene(camera, self.Y[:, [0, 2]], scene_rng, config.clutter)
        self.distractors = (make_distractors(extra_rng, self.scene, config.bgr("skin"),
                                             config.bgr("shirt"))
                            if config.distractors else [])
        self.illumination = Illumination.random(extra_rng) if config.illumination else None
        self.noise = SensorNoise(noise_rng, config.noise_sigma, H, W)
        self.floor = floor_pixels(self.rays, camera, self.scene.depth) \
            if config.shadow > 0 else None                                # (H, W) or None

    def __len__(self) -> int:
        return len(self.Y)

    def background(self) -> np.ndarray:
        """The empty scene (H, W, 3) uint8 BGR: no person, no distractors, no
        illumination change, no noise (a clean background plate)."""
        return optics_blur(self.scene.image, self.config.blur_sigma)

    def person(self, i: int) -> PersonLayer:
        """The person's z-buffer layer of frame i."""
        ends_cam = self.camera.to_camera(self.ends[i])
        return rasterise_person(ends_cam, self.windows[i], self.rays, self.colours,
                                self.light, self.radii, self.config.body)

    def render(self, i: int) -> Frame:
        """Frame i."""
        rng = np.random.default_rng([self.config.seed, 1, i])
        time = i / self.fps
        image = self.scene.image.copy()
        depth = self.scene.depth
        if self.distractors:
            depth = depth.copy()
            draw_distractors(image, depth, self.distractors, time, self.camera, self.rays,
                             self.light)
        if self.floor is not None:
            cast_shadow(image, self.ends[i], self.radii, self.camera, self.floor,
                        self.config.shadow)
        layer = self.person(i)
        win = layer.window
        shown = (layer.part >= 0) & (layer.depth < depth[win])
        layer.part[~shown] = -1
        image[win][shown] = np.clip(layer.colour[shown] + 0.5, 0, 255).astype(np.uint8)
        if self.illumination is not None:
            image = apply_gain(image, self.illumination.gain(time, *image.shape[:2]))
        image = optics_blur(image, self.config.blur_sigma)
        return Frame(image=self.noise.add(image, rng), person=layer)

    def frames(self) -> Iterator[Frame]:
        """All frames in order."""
        for i in range(len(self)):
            yield self.render(i)


def floor_pixels(rays: np.ndarray, camera: Camera, scene_depth: np.ndarray) -> np.ndarray:
    """Pixels (H, W) bool where the empty scene shows the floor y = 0: the ray's floor
    hit t = -C_y / D_y (D = R^T d, so t is the camera depth) is the scene's depth."""
    D = rays @ camera.R
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -camera.centre[1] / D[..., 1]
    return (t > 0) & (np.abs(t - scene_depth) < 0.01 * t)


def cast_shadow(image: np.ndarray, ends: np.ndarray, radii: np.ndarray, camera: Camera,
                floor: np.ndarray, strength: float, light: np.ndarray = LIGHT) -> None:
    """Darken, in place, the floor pixels in the person's shadow.

    Each part's cap circles are projected along the light onto the floor y = 0,
    P' = P - (P_y / l_y) l, then into the image; the union of their convex hulls,
    its edge softened by a 1.5 px Gaussian, darkens ``image`` (H, W, 3) by up to
    ``strength`` where ``floor`` (H, W) is True.
    """
    import cv2
    pts = cylinder_outline(ends, radii, 16)                             # (P, 32, 3)
    on_floor = pts - (pts[..., 1:2] / light[1]) * light
    uv = camera.project(on_floor)
    mask = np.zeros(floor.shape, np.float32)
    for part in uv:
        if np.all(np.isfinite(part)):
            hull = cv2.convexHull(np.round(part * 16).astype(np.int32))
            cv2.fillConvexPoly(mask, hull, 1.0, cv2.LINE_AA, shift=4)
    mask = cv2.GaussianBlur(mask, (0, 0), 1.5) * floor
    image[:] = np.clip(image * (1.0 - strength * mask[..., None]) + 0.5, 0, 255
                       ).astype(np.uint8)


def draw_markers(image: np.ndarray, markers2d: np.ndarray, visible: np.ndarray,
                 radius: int = 3) -> np.ndarray:
    """A copy of ``image`` (H, W, 3) with markers (15, 2) drawn: green visible, red
    hidden, and the skeleton's axes in white."""
    import cv2
    out = image.copy()
    idx = {n: i for i, n in enumerate(MARKER_NAMES)}
    for a, b in PART_AXES:
        if a in idx and b in idx and np.all(np.isfinite(markers2d[[idx[a], idx[b]]])):
            pa, pb = (tuple(int(round(c)) for c in markers2d[idx[n]]) for n in (a, b))
            cv2.line(out, pa, pb, (255, 255, 255), 1, cv2.LINE_AA)
    for p, vis in zip(markers2d, visible):
        if np.all(np.isfinite(p)):
            cv2.circle(out, (int(round(p[0])), int(round(p[1]))), radius,
                       (0, 220, 0) if vis else (0, 0, 255), -1, cv2.LINE_AA)
    return out


__all__ = ["RenderConfig", "SequenceRenderer", "Frame", "Truth", "Framing", "ground_truth",
           "marker_visibility", "own_parts", "view_indices", "framing", "default_camera",
           "loop_clip", "resample", "walking_yaw", "heading", "draw_markers"]
