"""The scene around the rendered person: a textured room, clutter, distractors,
illumination change and sensor noise, so that background subtraction and colour
models meet real difficulties.

The room is a box centred on the person's path (world Y up, floor y = 0): a wooden
floor with a rug, four papered walls with posters, a door, a window and a bookcase,
a ceiling with light panels, and boxes standing along the walls *behind* the path as
seen from the camera (so they never hide the person). The empty scene is ray cast
once per sequence, at twice the resolution (each pixel's ray meets the floor plane,
a wall, the ceiling or a box, which is the ground-plane homography of the floor
texture made exact also under lens distortion), textures sampled with mip levels
and area-averaged down to the image.

Everything is pure numpy/OpenCV; every random choice comes from the generator
passed in, so the same seed gives the same scene.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from .body.camera import Camera
from .render_person import cylinder_entry, pixel_windows, sphere_entry

TEXEL = 0.01          # metres per texel of the floor, wall and ceiling textures
SUPERSAMPLE = 2       # rays per pixel along each axis for the empty scene


# ---------------------------------------------------------------------- geometry
def pixel_rays(camera: Camera, scale: int = 1) -> np.ndarray:
    """Ray directions (H*scale, W*scale, 3) = (x, y, 1) in camera coordinates.

    (x, y) are the undistorted normalised coordinates of the (sub-)pixel centres;
    pixel (u, v) of the image is centred at integer (u, v) (OpenCV), so sub-pixel j
    of ``scale`` is at u = (j + 0.5) / scale - 0.5.
    """
    H, W = camera.height * scale, camera.width * scale
    u = (np.arange(W) + 0.5) / scale - 0.5
    v = (np.arange(H) + 0.5) / scale - 0.5
    uu, vv = np.meshgrid(u, v)
    pix = np.stack([uu, vv], axis=-1)
    if camera.has_distortion:
        xy = camera.normalised(pix)
    else:
        Kinv = np.linalg.inv(camera.K)
        xy = pix @ Kinv[:2, :2].T + Kinv[:2, 2]
    return np.concatenate([xy, np.ones((H, W, 1))], axis=-1)


@dataclass(frozen=True)
class Room:
    """A box room: floor y = 0, ceiling y = ``height``, walls at ``centre`` +- ``half``.

    Attributes
    ----------
    centre : ndarray of shape (2,)
        (x, z) of the room's centre, metres.
    half : float
        Half the side of the square floor, metres.
    height : float
        Ceiling height, metres.
    """

    centre: np.ndarray
    half: float
    height: float


@dataclass(frozen=True)
class Box:
    """An axis-aligned box standing on the floor (clutter), corners ``lo``/``hi``
    (3,) in world metres, BGR ``colour`` (3,)."""

    lo: np.ndarray
    hi: np.ndarray
    colour: np.ndarray


@dataclass
class Scene:
    """The empty scene seen by the camera.

    Attributes
    ----------
    image : ndarray of uint8, shape (H, W, 3)
        BGR colour, sharp (before the optics blur).
    depth : ndarray of float32, shape (H, W)
        Camera depth z of the scene surface at each pixel, metres.
    room : Room
    boxes : list of Box
    away : ndarray of shape (2,)
        Unit (x, z) direction from the camera towards the path: "behind the person".
    path_radius : float
        Radius of the person's path about the room centre, metres.
    """

    image: np.ndarray
    depth: np.ndarray
    room: Room
    boxes: list
    away: np.ndarray
    path_radius: float


def room_around(path_xz: np.ndarray, camera: Camera) -> tuple[Room, np.ndarray, float]:
    """A room holding the path (T, 2) and the camera; also the away direction and
    the path's radius."""
    centre = 0.5 * (path_xz.min(axis=0) + path_xz.max(axis=0))
    radius = float(np.max(np.linalg.norm(path_xz - centre, axis=1))) + 0.4
    cam = camera.centre
    half = max(6.0, float(np.max(np.abs(cam[[0, 2]] - centre))) + 1.5, radius + 3.0)
    height = max(3.2, float(cam[1]) + 1.0)
    away = centre - cam[[0, 2]]
    n = np.linalg.norm(away)
    if n < 1e-6:   # camera straight above the path: use its viewing direction
        away = camera.R[2, [0, 2]]
        n = np.linalg.norm(away)
    away = away / n if n > 1e-9 else np.array([1.0, 0.0])
    return Room(centre=centre, half=half, height=height), away, radius


# ---------------------------------------------------------------------- textures
def smooth_noise(rng: np.random.Generator, shape: tuple, cell: tuple) -> np.ndarray:
    """Unit-variance-ish smooth noise (h, w) float32 with features ``cell`` (ch, cw) texels."""
    h, w = shape
    small = rng.standard_normal((max(2, h // cell[0] + 2), max(2, w // cell[1] + 2)))
    return cv2.resize(small.astype(np.float32), (w, h), interpolation=cv2.INTER_CUBIC)


def floor_texture(rng: np.random.Generator, size: int) -> np.ndarray:
    """Grey oak planks, 14 cm wide, staggered, with grain and seams (size, size, 3) uint8."""
    img = np.empty((size, size, 3), np.float32)
    base = np.array([122, 132, 142], np.float32) * rng.uniform(0.9, 1.1)  # grey oak, BGR
    pw = int(round(0.14 / TEXEL))
    for r0 in range(0, size, pw):
        x = -int(rng.integers(0, int(2.0 / TEXEL)))
        while x < size:
            length = int(rng.uniform(1.2, 2.6) / TEXEL)
            tint = base * rng.uniform(0.78, 1.08) * (1 + rng.normal(0, 0.012, 3))
            img[r0:r0 + pw, max(x, 0):x + length] = tint
            img[r0:r0 + pw, max(x, 0):max(x, 0) + 1] *= 0.55        # butt joint
            x += length
        img[r0:r0 + 1] *= 0.5                                      # long seam
    grain = smooth_noise(rng, (size, size), (1, 48))
    img *= (1.0 + 0.06 * grain)[..., None]
    img *= (1.0 + 0.05 * smooth_noise(rng, (size, size), (90, 90)))[..., None]
    _rug(rng, img)
    return np.clip(img, 0, 255).astype(np.uint8)


def _rug(rng: np.random.Generator, img: np.ndarray) -> None:
    """A patterned rug near the middle of the floor texture, drawn in place."""
    size = img.shape[0]
    w, h = int(rng.uniform(1.6, 2.4) / TEXEL), int(rng.uniform(2.4, 3.4) / TEXEL)
    cx = size // 2 + int(rng.uniform(-1.5, 1.5) / TEXEL)
    cy = size // 2 + int(rng.uniform(-1.5, 1.5) / TEXEL)
    x0, y0 = cx - w // 2, cy - h // 2
    field = np.array(rng.choice([[60, 60, 150], [120, 90, 60], [70, 110, 90]]), np.float32)
    border = field * 0.5 + np.array([20, 40, 80])
    cv2.rectangle(img, (x0, y0), (x0 + w, y0 + h), border.tolist(), -1)
    m = int(0.15 / TEXEL)
    cv2.rectangle(img, (x0 + m, y0 + m), (x0 + w - m, y0 + h - m), field.tolist(), -1)
    diamond = np.array([[cx, y0 + 2 * m], [x0 + w - 2 * m, cy], [cx, y0 + h - 2 * m],
                        [x0 + 2 * m, cy]], np.int32)
    cv2.polylines(img, [diamond], True, (200, 190, 170), int(0.04 / TEXEL))
    cv2.circle(img, (cx, cy), int(0.2 / TEXEL), (40, 150, 200), -1)


def wall_texture(rng: np.random.Generator, length: int, height: int,
                 door: bool, window: bool) -> np.ndarray:
    """Papered wall (height, length, 3) uint8: paint, skirting, posters, shelves."""
    paint = np.array(rng.choice([[205, 215, 222], [185, 200, 210], [200, 220, 215],
                                 [170, 190, 205], [215, 210, 200]]), np.float32)
    img = np.empty((height, length, 3), np.float32)
    img[:] = paint * rng.uniform(0.92, 1.04)
    stripes = np.cos(np.arange(length) * (2 * np.pi / (0.3 / TEXEL))) > 0.6
    img[:, stripes] *= 0.96
    img *= (1.0 + 0.04 * smooth_noise(rng, (height, length), (40, 40)))[..., None]
    skirting = int(0.12 / TEXEL)
    img[height - skirting:] = np.array([235, 238, 240], np.float32) * 0.9
    img[height - skirting] *= 0.6
    slots = list(range(int(0.5 / TEXEL), length - int(1.5 / TEXEL), int(1.7 / TEXEL)))
    rng.shuffle(slots)
    items = (["door"] if door else []) + (["window"] if window else []) + ["shelf"] + \
        ["poster"] * 4
    for item, x in zip(items, slots):
        _WALL_ITEMS[item](rng, img, x)
    return np.clip(img, 0, 255).astype(np.uint8)


def _door(rng, img, x):
    h = img.shape[0]
    w, dh = int(0.9 / TEXEL), int(2.05 / TEXEL)
    wood = np.array([50, 80, 120], np.float32) * rng.uniform(0.8, 1.2)
    cv2.rectangle(img, (x - 8, h - dh - 8), (x + w + 8, h), (235, 235, 235), -1)
    cv2.rectangle(img, (x, h - dh), (x + w, h), wood.tolist(), -1)
    for y0 in (h - dh + 20, h - dh // 2 + 10):
        cv2.rectangle(img, (x + 15, y0), (x + w - 15, y0 + dh // 2 - 40),
                      (wood * 0.8).tolist(), 3)
    cv2.circle(img, (x + w - 12, h - int(1.0 / TEXEL)), 4, (60, 170, 200), -1)


def _window(rng, img, x):
    h = img.shape[0]
    w, wh, sill = int(1.3 / TEXEL), int(1.1 / TEXEL), int(0.95 / TEXEL)
    y1 = h - sill
    y0 = y1 - wh
    sky = np.linspace([250, 225, 200], [235, 200, 160], wh).astype(np.float32)
    img[y0:y1, x:x + w] = sky[:, None, :]
    cv2.rectangle(img, (x, y0 + int(0.75 * wh)), (x + w, y1), (90, 140, 110), -1)   # trees
    cv2.rectangle(img, (x, y0), (x + w, y1), (245, 245, 245), 6)
    cv2.line(img, (x + w // 2, y0), (x + w // 2, y1), (245, 245, 245), 5)
    cv2.line(img, (x, y0 + wh // 2), (x + w, y0 + wh // 2), (245, 245, 245), 5)


def _shelf(rng, img, x):
    """A bookcase: shelves of many-coloured books (flat on the wall)."""
    h = img.shape[0]
    w, sh = int(1.2 / TEXEL), int(1.9 / TEXEL)
    y0 = h - sh
    cv2.rectangle(img, (x, y0), (x + w, h), (60, 90, 125), -1)
    board = int(0.38 / TEXEL)
    for y in range(y0 + 8, h - board // 2, board):
        bx = x + 6
        while bx < x + w - 12:
            bw = int(rng.integers(2, 6))
            bh = int(rng.uniform(0.6, 0.9) * (board - 10))
            colour = rng.uniform(30, 230, 3)
            img[y + board - 10 - bh:y + board - 10, bx:bx + bw] = colour
            bx += bw + 1
        cv2.rectangle(img, (x, y + board - 10), (x + w, y + board - 4), (50, 75, 105), -1)


def _poster(rng, img, x):
    h = img.shape[0]
    w, ph = int(rng.uniform(0.5, 1.0) / TEXEL), int(rng.uniform(0.6, 1.0) / TEXEL)
    y0 = h - int(rng.uniform(1.5, 1.9) / TEXEL) - ph // 2
    bg = rng.uniform(40, 230, 3)
    cv2.rectangle(img, (x - 4, y0 - 4), (x + w + 4, y0 + ph + 4), (30, 30, 30), -1)
    cv2.rectangle(img, (x, y0), (x + w, y0 + ph), bg.tolist(), -1)
    for _ in range(int(rng.integers(2, 6))):
        c = rng.uniform(0, 255, 3).tolist()
        if rng.random() < 0.5:
            cv2.circle(img, (x + int(rng.integers(0, w)), y0 + int(rng.integers(0, ph))),
                       int(rng.integers(8, max(9, w // 3))), c, -1)
        else:
            yy = y0 + int(rng.integers(0, ph - 10))
            cv2.rectangle(img, (x + 5, yy), (x + w - 5, yy + int(rng.integers(4, 20))), c, -1)


_WALL_ITEMS = {"door": _door, "window": _window, "shelf": _shelf, "poster": _poster}


def ceiling_texture(rng: np.random.Generator, size: int) -> np.ndarray:
    """Off-white ceiling with a grid of bright light panels (size, size, 3) uint8."""
    img = np.full((size, size, 3), 228, np.float32)
    img *= (1.0 + 0.03 * smooth_noise(rng, (size, size), (60, 60)))[..., None]
    step, panel = int(2.4 / TEXEL), int(0.6 / TEXEL)
    for y in range(step // 2, size, step):
        for x in range(step // 2, size, step):
            cv2.rectangle(img, (x, y), (x + panel, y + panel), (255, 255, 255), -1)
            cv2.rectangle(img, (x, y), (x + panel, y + panel), (170, 170, 170), 2)
    return np.clip(img, 0, 255).astype(np.uint8)


def place_boxes(rng: np.random.Generator, room: Room, away: np.ndarray, radius: float,
                n: int = 6) -> list:
    """Boxes standing along the walls, all of them beyond the path as seen from the
    camera (their nearest corner more than ``radius`` + 1 m behind the path's centre
    along ``away``), so they never come between the camera and the person."""
    palette = np.array([[70, 120, 160], [130, 130, 130], [40, 70, 100], [150, 100, 60],
                        [60, 130, 70], [60, 60, 170], [140, 160, 190]], np.float32)
    boxes = []
    for _ in range(400):
        if len(boxes) == n:
            break
        size = np.array([rng.uniform(0.4, 1.2), rng.uniform(0.3, 1.6), rng.uniform(0.4, 1.0)])
        wall = int(rng.integers(0, 4))
        along = rng.uniform(-room.half + 0.8, room.half - 0.8)
        gap = rng.uniform(0.05, 0.4)
        c = room.centre.copy()
        if wall < 2:
            c = c + [(1 if wall == 0 else -1) * (room.half - gap - size[0] / 2), along]
        else:
            c = c + [along, (1 if wall == 2 else -1) * (room.half - gap - size[2] / 2)]
        corners = c + np.array([[sx * size[0] / 2, sz * size[2] / 2]
                                for sx in (-1, 1) for sz in (-1, 1)])
        if np.min((corners - room.centre) @ away) < radius + 1.0:
            continue
        lo = np.array([c[0] - size[0] / 2, 0.0, c[1] - size[2] / 2])
        hi = np.array([c[0] + size[0] / 2, size[1], c[1] + size[2] / 2])
        if any(np.all(lo < b.hi + 0.05) and np.all(hi > b.lo - 0.05) for b in boxes):
            continue
        colour = palette[int(rng.integers(0, len(palette)))] * rng.uniform(0.85, 1.15)
        boxes.append(Box(lo=lo, hi=hi, colour=colour))
    return boxes


# ---------------------------------------------------------------------- ray casting
def _mip_sample(pyramid: list, u: np.ndarray, v: np.ndarray, level: np.ndarray) -> np.ndarray:
    """Bilinear texture lookups (N, 3) float32 at texel coordinates (u, v) (N,) of
    level 0, each from the pyramid level nearest its footprint ``level`` (N,)."""
    out = np.zeros((len(u), 3), np.float32)
    for lv, tex in enumerate(pyramid):
        sel = level == lv
        if not sel.any():
            continue
        s = 0.5 ** lv
        out[sel] = _remap_points(tex, (u[sel] + 0.5) * s - 0.5, (v[sel] + 0.5) * s - 0.5)
    return out


def _remap_points(tex: np.ndarray, u: np.ndarray, v: np.ndarray, row: int = 1024) -> np.ndarray:
    """cv2.remap at scattered points (N,), as rows of ``row`` (remap's maps are
    limited to 32767 per side): colours (N, 3)."""
    n = len(u)
    pad = (-n) % row
    mu = np.concatenate([u, np.zeros(pad)]).astype(np.float32).reshape(-1, row)
    mv = np.concatenate([v, np.zeros(pad)]).astype(np.float32).reshape(-1, row)
    out = cv2.remap(tex, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101)
    return out.reshape(-1, 3)[:n]


def _pyramid(tex: np.ndarray, levels: int = 6) -> list:
    pyr = [tex]
    for _ in range(levels - 1):
        if min(pyr[-1].shape[:2]) < 8:
            break
        pyr.append(cv2.pyrDown(pyr[-1]))
    return pyr


def _footprint_level(P: np.ndarray, shape: tuple, scale: int, n_levels: int) -> np.ndarray:
    """Mip level (H*W,) from the world distance between neighbouring hit points,
    one image pixel apart (``scale`` sub-pixels)."""
    grid = P.reshape(shape + (3,))
    du = np.linalg.norm(np.diff(grid, axis=1, append=grid[:, -1:]), axis=-1)
    dv = np.linalg.norm(np.diff(grid, axis=0, append=grid[-1:]), axis=-1)
    foot = np.maximum(du, dv) * scale / TEXEL
    # neighbours on different surfaces (edges) give huge footprints: cap them
    lv = np.floor(np.log2(np.clip(foot, 1.0, 2.0 ** (n_levels - 1))) + 0.5)
    return lv.astype(np.int32).ravel()


def cast_scene(camera: Camera, room: Room, boxes: list, textures: dict,
               scale: int = SUPERSAMPLE) -> tuple[np.ndarray, np.ndarray]:
    """Ray cast the empty room: colour (H, W, 3) uint8 and depth (H, W) float32.

    Each ray X = C + t D (D = R^T (x, y, 1), so t is the camera depth) leaves the box
    room through the nearest of the six planes ahead of it; boxes are slab-tested in
    front of that. Lighting: a point light under the ceiling's centre, Lambertian,
    with ambient.
    """
    rays = pixel_rays(camera, scale).astype(np.float32)
    shape = rays.shape[:2]
    D = (rays.reshape(-1, 3) @ camera.R.astype(np.float32))          # R^T d, row-wise
    C = camera.centre.astype(np.float32)
    lo = np.array([room.centre[0] - room.half, 0.0, room.centre[1] - room.half], np.float32)
    hi = np.array([room.centre[0] + room.half, room.height, room.centre[1] + room.half],
                  np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        plane = np.where(D > 0, hi, lo)
        t_axes = np.where(np.abs(D) > 1e-9, (plane - C) / D, np.inf)
    t_axes = np.where(t_axes > 0, t_axes, np.inf)
    axis = np.argmin(t_axes, axis=1)
    t = t_axes[np.arange(len(D)), axis]
    # surface ids: 0 floor, 1 ceiling, 2 wall +x, 3 wall -x, 4 wall +z, 5 wall -z, 6+ boxes
    surf = np.where(axis == 1, np.where(D[:, 1] > 0, 1, 0),
                    np.where(axis == 0, np.where(D[:, 0] > 0, 2, 3),
                             np.where(D[:, 2] > 0, 4, 5))).astype(np.int32)
    normal = np.zeros_like(D)
    normal[np.arange(len(D)), axis] = -np.sign(D[np.arange(len(D)), axis])
    for b, box in enumerate(boxes):
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (box.lo.astype(np.float32) - C) / D
            t2 = (box.hi.astype(np.float32) - C) / D
        tn, tf = np.minimum(t1, t2), np.maximum(t1, t2)
        enter_axis = np.argmax(tn, axis=1)
        t_near, t_far = tn.max(axis=1), tf.min(axis=1)
        hit = (t_near <= t_far) & (t_near > 0) & (t_near < t)
        t[hit] = t_near[hit]
        surf[hit] = 6 + b
        nb = np.zeros((hit.sum(), 3), np.float32)
        ia = enter_axis[hit]
        nb[np.arange(len(ia)), ia] = -np.sign(D[hit, ia])
        normal[hit] = nb
    P = C + t[:, None] * D
    colour = _shade_surfaces(P, surf, normal, shape, scale, room, boxes, textures)
    H, W = camera.height, camera.width
    image = cv2.resize(colour.reshape(shape + (3,)), (W, H), interpolation=cv2.INTER_AREA)
    depth = t.reshape(H, scale, W, scale).min(axis=(1, 3))
    return np.clip(image + 0.5, 0, 255).astype(np.uint8), depth.astype(np.float32)


def _shade_surfaces(P, surf, normal, shape, scale, room, boxes, textures) -> np.ndarray:
    """Texture and light every hit point: colours (N, 3) float32."""
    pyramids = {k: _pyramid(v) for k, v in textures.items()}
    n_levels = min(len(p) for p in pyramids.values())
    level = _footprint_level(P, shape, scale, n_levels)
    colour = np.zeros((len(P), 3), np.float32)
    x0, z0 = room.centre - room.half
    texcoord = {  # surface id -> (texture, u, v) in texels
        0: ("floor", (P[:, 0] - x0) / TEXEL, (P[:, 2] - z0) / TEXEL),
        1: ("ceiling", (P[:, 0] - x0) / TEXEL, (P[:, 2] - z0) / TEXEL),
        2: ("wall0", (P[:, 2] - z0) / TEXEL, (room.height - P[:, 1]) / TEXEL),
        3: ("wall1", (P[:, 2] - z0) / TEXEL, (room.height - P[:, 1]) / TEXEL),
        4: ("wall2", (P[:, 0] - x0) / TEXEL, (room.height - P[:, 1]) / TEXEL),
        5: ("wall3", (P[:, 0] - x0) / TEXEL, (room.height - P[:, 1]) / TEXEL),
    }
    for sid, (name, u, v) in texcoord.items():
        sel = surf == sid
        if sel.any():
            colour[sel] = _mip_sample(pyramids[name], u[sel], v[sel], level[sel])
    for b, box in enumerate(boxes):
        sel = surf == 6 + b
        if sel.any():
            colour[sel] = box.colour * _box_detail(P[sel], normal[sel], box)[:, None]
    light = np.array([room.centre[0], room.height - 0.05, room.centre[1]], np.float32)
    to_light = light - P
    dist = np.linalg.norm(to_light, axis=1)
    lam = np.maximum(np.einsum("ij,ij->i", normal, to_light) / np.maximum(dist, 1e-6), 0)
    fall = 1.0 / (1.0 + (dist / (0.9 * room.half)) ** 2)
    ceiling = surf == 1
    shade = np.where(ceiling, 0.95, 0.5 + 1.0 * lam * fall)
    return colour * shade[:, None]


def _box_detail(P: np.ndarray, n: np.ndarray, box: Box) -> np.ndarray:
    """Darkened edges and a faint texture on a box face: factors (N,)."""
    inner = np.minimum(P - box.lo, box.hi - P)           # distance to each face pair
    inner[np.abs(n) > 0.5] = np.inf                      # ignore the face's own axis
    edge = inner.min(axis=1)
    f = np.where(edge < 0.015, 0.6, 1.0)
    ripple = 1.0 + 0.04 * np.sin(P @ np.array([37.0, 53.0, 41.0], np.float32))
    return (f * ripple).astype(np.float32)


def build_scene(camera: Camera, path_xz: np.ndarray, rng: np.random.Generator,
                clutter: bool = True) -> Scene:
    """The empty scene for a person walking ``path_xz`` (T, 2) seen by ``camera``."""
    room, away, radius = room_around(path_xz, camera)
    side = int(math.ceil(2 * room.half / TEXEL))
    tall = int(math.ceil(room.height / TEXEL))
    doors = int(rng.integers(0, 4))
    textures = {"floor": floor_texture(rng, side), "ceiling": ceiling_texture(rng, side)}
    for w in range(4):
        textures[f"wall{w}"] = (wall_texture(rng, side, tall, door=w == doors,
                                             window=w != doors and rng.random() < 0.6)
                                if clutter else _plain_wall(rng, side, tall))
    boxes = place_boxes(rng, room, away, radius) if clutter else []
    image, depth = cast_scene(camera, room, boxes, textures)
    return Scene(image=image, depth=depth, room=room, boxes=boxes, away=away,
                 path_radius=radius)


def _plain_wall(rng: np.random.Generator, length: int, height: int) -> np.ndarray:
    img = np.full((height, length, 3), 205.0, np.float32)
    img *= (1.0 + 0.04 * smooth_noise(rng, (height, length), (40, 40)))[..., None]
    return np.clip(img, 0, 255).astype(np.uint8)


# ---------------------------------------------------------------------- distractors
@dataclass(frozen=True)
class Distractor:
    """A moving object behind the person: a bouncing ball or a walking "pedestrian"
    (a vertical cylinder with a ball on top).

    Attributes
    ----------
    kind : str
        ``"ball"`` or ``"pedestrian"``.
    start, end : ndarray of shape (3,)
        Ends of its back-and-forth path on the floor, world metres.
    period : float
        Seconds for one pass from start to end and back.
    radius, height : float
        Ball radius; the pedestrian's body radius and height.
    colour, colour2 : ndarray of shape (3,)
        BGR colours (body, head).
    """

    kind: str
    start: np.ndarray
    end: np.ndarray
    period: float
    radius: float
    height: float
    colour: np.ndarray
    colour2: np.ndarray

    def position(self, time: float) -> np.ndarray:
        """Floor point (3,) at ``time`` seconds (a triangle wave along the path)."""
        phase = (time / self.period) % 1.0
        a = 1.0 - abs(2.0 * phase - 1.0)
        return self.start + a * (self.end - self.start)

    def solids(self, time: float) -> list:
        """(kind, params) of the primitives at ``time``: ("sphere", (C, r, colour)) or
        ("cylinder", (A, B, r, colour)), world metres."""
        p = self.position(time)
        if self.kind == "ball":
            bounce = abs(math.sin(math.pi * time / 0.7))
            return [("sphere", (p + [0, self.radius + 0.7 * bounce, 0], self.radius,
                                self.colour))]
        body = ("cylinder", (p + [0, 0.02, 0], p + [0, self.height, 0], self.radius,
                             self.colour))
        head = ("sphere", (p + [0, self.height + 0.12, 0], 0.11, self.colour2))
        return [body, head]


def make_distractors(rng: np.random.Generator, scene: Scene, skin: np.ndarray,
                     shirt: np.ndarray) -> list:
    """Two distractors moving across the view behind the path: a ball and a
    pedestrian, in colours close to the person's skin and shirt (to trouble colour
    models), 1.5-2.5 m behind the path."""
    room, away = scene.room, scene.away
    side = np.array([-away[1], away[0]])
    out = []
    for kind, depth, colour, colour2 in (("ball", 1.5, skin, skin),
                                         ("pedestrian", 2.5, shirt * 0.8 + 20, skin)):
        base = room.centre + away * (scene.path_radius + depth + rng.uniform(0, 0.5))
        span = rng.uniform(1.5, 2.5)
        ends = [base - side * span, base + side * span]
        lim = room.half - 0.6
        ends = [room.centre + np.clip(e - room.centre, -lim, lim) for e in ends]
        start, end = (np.array([e[0], 0.0, e[1]]) for e in ends)
        out.append(Distractor(kind=kind, start=start, end=end,
                              period=float(rng.uniform(3.0, 6.0)),
                              radius=0.15 if kind == "ball" else 0.2, height=1.45,
                              colour=np.asarray(colour, float) * rng.uniform(0.9, 1.1),
                              colour2=np.asarray(colour2, float)))
    return out


def draw_distractors(image: np.ndarray, depth: np.ndarray, distractors: list, time: float,
                     camera: Camera, rays: np.ndarray, light: np.ndarray) -> None:
    """Draw the distractors at ``time`` into ``image`` (H, W, 3) uint8 and ``depth``
    (H, W) in place, depth-tested against the scene."""
    for dis in distractors:
        for kind, params in dis.solids(time):
            if kind == "sphere":
                C, r, colour = params
                box = C + r * np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1)
                                        for sz in (-1, 1)])
            else:
                A, B, r, colour = params
                box = np.concatenate([A + r * np.array([[sx, 0, sz] for sx in (-1, 1)
                                                        for sz in (-1, 1)]),
                                      B + r * np.array([[sx, 0, sz] for sx in (-1, 1)
                                                        for sz in (-1, 1)])])
            t0, t1, l0, l1 = pixel_windows(box, camera)
            if t0 >= t1:
                continue
            d = rays[t0:t1, l0:l1]
            if kind == "sphere":
                Cc = camera.to_camera(C)
                t = sphere_entry(d, Cc, r)
                n_of = lambda dd, tt: (tt[:, None] * dd - Cc) / r
            else:
                Ac, Bc = camera.to_camera(A), camera.to_camera(B)
                t, kindc = cylinder_entry(d, Ac, Bc, np.float64(r), np.float64(r))
                w = (Bc - Ac) / np.linalg.norm(Bc - Ac)

                def n_of(dd, tt, Ac=Ac, w=w):
                    rel = tt[:, None] * dd - Ac
                    radial = rel - (rel @ w)[:, None] * w
                    return radial / np.maximum(np.linalg.norm(radial, axis=1,
                                                              keepdims=True), 1e-9)
            win = (slice(t0, t1), slice(l0, l1))
            front = t < depth[win]
            if not front.any():
                continue
            n = n_of(d[front], t[front])
            shade = 0.45 + 0.6 * np.maximum(n @ light, 0)
            image[win][front] = np.clip(shade[:, None] * colour, 0, 255).astype(np.uint8)
            depth[win][front] = t[front]


# ---------------------------------------------------------------------- light, optics, noise
@dataclass(frozen=True)
class Illumination:
    """Slow illumination change: a global gain oscillation times a tilted gradient
    whose direction turns, as when clouds pass a window::

        g(x, y, t) = (1 + a sin(2 pi t / P + phi)) (1 + b ((x - 1/2) cos th(t)
                     + (y - 1/2) sin th(t))),   th(t) = th0 + omega t

    with x, y in [0, 1] across the image.
    """

    amplitude: float
    period: float
    phase: float
    gradient: float
    angle: float
    turn: float

    @classmethod
    def random(cls, rng: np.random.Generator) -> "Illumination":
        return cls(amplitude=float(rng.uniform(0.12, 0.2)), period=float(rng.uniform(2, 4)),
                   phase=float(rng.uniform(0, 2 * np.pi)), gradient=float(rng.uniform(0.2, 0.35)),
                   angle=float(rng.uniform(0, 2 * np.pi)), turn=float(rng.uniform(0.5, 1.0)))

    def gain(self, time: float, height: int, width: int) -> np.ndarray:
        """The gain field (height, width) float32 at ``time`` seconds."""
        y, x = np.mgrid[0:1:12j, 0:1:16j]
        th = self.angle + self.turn * time
        g = (1 + self.amplitude * math.sin(2 * math.pi * time / self.period + self.phase)) * \
            (1 + self.gradient * ((x - 0.5) * math.cos(th) + (y - 0.5) * math.sin(th)))
        return cv2.resize(g.astype(np.float32), (width, height),
                          interpolation=cv2.INTER_LINEAR)


def apply_gain(image: np.ndarray, gain: np.ndarray) -> np.ndarray:
    """``image`` (H, W, 3) uint8 times ``gain`` (H, W), saturated to uint8."""
    out = image.astype(np.float32) * gain[..., None]
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)


def optics_blur(image: np.ndarray, sigma: float) -> np.ndarray:
    """The lens's point-spread function: a 3x3 Gaussian of ``sigma`` pixels."""
    if sigma <= 0:
        return image
    return cv2.GaussianBlur(image, (3, 3), sigma, borderType=cv2.BORDER_REFLECT_101)


class SensorNoise:
    """Additive Gaussian sensor noise of ``sigma`` grey levels, drawn fast.

    A few full-frame noise fields, a little larger than the image, are drawn once;
    each frame adds a crop of one of them at a random offset, chosen by the frame's
    own generator (independent from frame to frame, reproducible per seed).
    """

    FIELDS, MARGIN = 4, 24

    def __init__(self, rng: np.random.Generator, sigma: float, height: int, width: int):
        self.sigma, self.height, self.width = sigma, height, width
        m = self.MARGIN
        shape = (self.FIELDS, height + 2 * m, width + 2 * m, 3)
        self.fields = (np.round(rng.standard_normal(shape, dtype=np.float32) * sigma)
                       .astype(np.int16) if sigma > 0 else None)

    def add(self, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """``image`` (H, W, 3) uint8 plus noise, saturated."""
        if self.fields is None:
            return image
        k = int(rng.integers(0, self.FIELDS))
        dy, dx = (int(v) for v in rng.integers(0, 2 * self.MARGIN + 1, 2))
        crop = self.fields[k, dy:dy + self.height, dx:dx + self.width]
        return cv2.add(image, crop, dtype=cv2.CV_8U)
