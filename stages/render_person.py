"""The rendered person: the 10 tapered cylinders of the body model (paper §3), ray
cast per pixel into a z-buffer so that self-occlusion is right; or, to test the
pipeline on a body unlike its own model, capsules (each cylinder with a sphere of its
end radius on either end) of any girth.

Every part is a closed truncated cone: the axis runs from the proximal point A to the
distal point B (:data:`stages.body.skeleton.PART_AXES`), the radius grows linearly
from r0 at A to r1 at B (:data:`stages.body.skeleton.PART_RADII`), and flat caps
close both ends. Rays leave the camera centre through ``d = (x, y, 1)`` in camera
coordinates (x, y the undistorted normalised image coordinates of a pixel), so a
ray's parameter t is the depth z of the point ``t * d``: the z-buffer holds depths.

Pure numpy; no Python loop runs over pixels (only over the ten parts).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .body.camera import Camera
from .body.skeleton import PART_POINT_INDEX, PART_RADII

#: Which clothing colour each part wears (order of PART_NAMES): a short-sleeved shirt
#: on the torso and upper arms, skin on the head and forearms, trousers on the legs.
PART_CLOTHING = ("shirt", "skin", "shirt", "skin", "shirt", "skin",
                 "trousers", "trousers", "trousers", "trousers")

SIDE, PROXIMAL_CAP, DISTAL_CAP, PROXIMAL_SPHERE, DISTAL_SPHERE, MISS = 0, 1, 2, 3, 4, -1
BODIES = ("cylinders", "capsules")
_NEAR = 1e-3   # metres: hits closer than this to the camera centre are ignored


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...i->...", a, b)


def cylinder_entry(d: np.ndarray, A: np.ndarray, B: np.ndarray, r0: np.ndarray,
                   r1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First intersection of camera rays with closed tapered cylinders.

    With the axis direction w = (B - A) / L, the axial coordinate of ``t d`` is
    s(t) = t (d.w) - A.w and its radius r(s) = r0 + k s, k = (r1 - r0) / L. The side
    surface |t d - A|^2 - s^2 = r(s)^2 is a quadratic a t^2 + 2 beta t + c = 0 with::

        a = |d|^2 - (1 + k^2) (d.w)^2
        beta = -(d.A + (d.w) s0 + k q (d.w)),   s0 = -A.w,  q = r0 + k s0
        c = |A|^2 - s0^2 - q^2

    whose roots count where 0 <= s <= L; the caps are the planes s = 0 and s = L
    within radius r0 and r1. The entry is the nearest valid hit in front of the camera.

    Parameters
    ----------
    d : ndarray of shape (..., 3)
        Ray directions (x, y, 1) in camera coordinates.
    A, B : ndarray broadcastable to (..., 3)
        Proximal and distal axis points in camera coordinates, metres.
    r0, r1 : ndarray broadcastable to (...)
        Radii at A and at B, metres.

    Returns
    -------
    t : ndarray of shape (...)
        Depth of the entry point, ``inf`` where the ray misses.
    kind : ndarray of int8, shape (...)
        SIDE, PROXIMAL_CAP, DISTAL_CAP or MISS.
    """
    axis = B - A
    L = np.sqrt(_dot(axis, axis))
    w = axis / L[..., None]
    k = (r1 - r0) / L
    dw = _dot(d, w)
    s0 = -_dot(A, w)
    q = r0 + k * s0
    a = _dot(d, d) - (1.0 + k * k) * dw * dw
    beta = -(_dot(d, A) + dw * s0 + k * q * dw)
    c = _dot(A, A) - s0 * s0 - q * q
    disc = beta * beta - a * c
    root = np.sqrt(np.maximum(disc, 0.0))
    ok_a = (np.abs(a) > 1e-12) & (disc >= 0)
    safe_a = np.where(ok_a, a, 1.0)
    hits = []
    for sign in (-1.0, 1.0):
        t = (-beta + sign * root) / safe_a
        s = t * dw + s0
        hits.append(np.where(ok_a & (s >= 0) & (s <= L) & (t > _NEAR), t, np.inf))
    safe_dw = np.where(np.abs(dw) > 1e-12, dw, 1e-12)
    for s_cap, r_cap in ((0.0, r0), (L, r1)):
        t = (s_cap - s0) / safe_dw
        rel = t[..., None] * d - A - np.asarray(s_cap)[..., None] * w
        inside = (_dot(rel, rel) <= r_cap * r_cap) & (np.abs(dw) > 1e-12) & (t > _NEAR)
        hits.append(np.where(inside, t, np.inf))
    stack = np.stack(hits, axis=-1)                      # (..., 4): side-, side+, caps
    which = np.argmin(stack, axis=-1)
    t = np.take_along_axis(stack, which[..., None], axis=-1)[..., 0]
    kind = np.where(np.isfinite(t),
                    np.array([SIDE, SIDE, PROXIMAL_CAP, DISTAL_CAP], np.int8)[which],
                    np.int8(MISS))
    return t, kind


def sphere_entry(d: np.ndarray, C: np.ndarray, r: float) -> np.ndarray:
    """Depth (...,) where rays d (..., 3) = (x, y, 1) enter the sphere (C, r), camera
    coordinates; ``inf`` where they miss. |t d - C|^2 = r^2."""
    a = np.einsum("...i,...i->...", d, d)
    beta = -(d @ C)
    disc = beta * beta - a * (C @ C - r * r)
    t = (-beta - np.sqrt(np.maximum(disc, 0))) / a
    return np.where((disc >= 0) & (t > _NEAR), t, np.inf)


def capsule_entry(d: np.ndarray, A: np.ndarray, B: np.ndarray, r0: float, r1: float
                  ) -> tuple[np.ndarray, np.ndarray]:
    """First intersection of rays with a tapered cylinder and the spheres (A, r0) and
    (B, r1) on its ends: like :func:`cylinder_entry`, kinds also PROXIMAL_SPHERE and
    DISTAL_SPHERE."""
    t, kind = cylinder_entry(d, A, B, r0, r1)
    for C, r, k in ((A, r0, PROXIMAL_SPHERE), (B, r1, DISTAL_SPHERE)):
        ts = sphere_entry(d, C, r)
        nearer = ts < t
        t = np.where(nearer, ts, t)
        kind = np.where(nearer, np.int8(k), kind)
    return t, kind


def cylinder_normals(d: np.ndarray, t: np.ndarray, kind: np.ndarray, A: np.ndarray,
                     B: np.ndarray, r0: float, r1: float) -> np.ndarray:
    """Outward unit normals (N, 3) at the hits ``t * d`` (N,) of one tapered cylinder.

    On the side the normal is the radial direction tilted against the taper,
    n ~ e_r - k w; on the caps it is -w (proximal) or +w (distal).
    """
    axis = B - A
    L = np.linalg.norm(axis)
    w = axis / L
    k = (r1 - r0) / L
    rel = t[:, None] * d - A
    radial = rel - (rel @ w)[:, None] * w
    radial /= np.maximum(np.linalg.norm(radial, axis=1, keepdims=True), 1e-12)
    n = radial - k * w
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    n[kind == PROXIMAL_CAP] = -w
    n[kind == DISTAL_CAP] = w
    for k, C, r in ((PROXIMAL_SPHERE, A, r0), (DISTAL_SPHERE, B, r1)):
        on = kind == k
        n[on] = (t[on, None] * d[on] - C) / r
    return n


def lambert(normals: np.ndarray, d: np.ndarray, light: np.ndarray) -> np.ndarray:
    """Simple shading (N,): ambient + diffuse from ``light`` + a little camera fill.

    shade = 0.45 + 0.45 max(0, n.l) + 0.25 max(0, n.v), with v the unit vector from
    the surface towards the camera (indoor light: soft shadows).
    """
    v = -d / np.linalg.norm(d, axis=1, keepdims=True)
    return (0.45 + 0.45 * np.maximum(normals @ light, 0.0)
            + 0.25 * np.maximum(np.einsum("ij,ij->i", normals, v), 0.0))


# ------------------------------------------------------------------ windows
def circle_points(A: np.ndarray, B: np.ndarray, radius: np.ndarray, at_b: bool,
                  n: int = 32) -> np.ndarray:
    """Points (..., n, 3) on the cap circle at A (or at B) of axes A->B (..., 3)."""
    w = B - A
    w = w / np.linalg.norm(w, axis=-1, keepdims=True)
    helper = np.where(np.abs(w[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    e1 = np.cross(w, helper)
    e1 /= np.linalg.norm(e1, axis=-1, keepdims=True)
    e2 = np.cross(w, e1)
    ang = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    centre = B if at_b else A
    ring = (np.cos(ang)[:, None] * e1[..., None, :] + np.sin(ang)[:, None] * e2[..., None, :])
    return centre[..., None, :] + radius[..., None, None] * ring


def cylinder_outline(ends: np.ndarray, radii: np.ndarray = PART_RADII,
                     n: int = 32) -> np.ndarray:
    """Points (..., P, 2n, 3) on both cap circles of each part.

    A truncated cone is the convex hull of its two cap discs, so the projections of
    these circles bound its image.

    Parameters
    ----------
    ends : ndarray of shape (..., P, 2, 3)
        Part axis endpoints (world), from :func:`stages.body.skeleton.part_endpoints`.
    radii : ndarray of shape (P, 2)
    """
    A, B = ends[..., 0, :], ends[..., 1, :]
    r0 = np.broadcast_to(radii[:, 0], A.shape[:-1])
    r1 = np.broadcast_to(radii[:, 1], A.shape[:-1])
    return np.concatenate([circle_points(A, B, r0, False, n),
                           circle_points(A, B, r1, True, n)], axis=-2)


def body_outline(ends: np.ndarray, radii: np.ndarray = PART_RADII,
                 body: str = "cylinders", n: int = 32) -> np.ndarray:
    """Points (..., P, 2n, 3) whose projections bound each part's image: the cap
    circles, for capsules moved out along the axis by the end spheres' radii (a
    sphere (A, r) lies within the cylinder of radius r from A - r w to A + r w)."""
    if body == "cylinders":
        return cylinder_outline(ends, radii, n)
    A, B = ends[..., 0, :], ends[..., 1, :]
    w = (B - A) / np.linalg.norm(B - A, axis=-1, keepdims=True)
    out = np.stack([A - radii[:, 0, None] * w, B + radii[:, 1, None] * w], axis=-2)
    return cylinder_outline(out, radii, n)


def pixel_windows(outline: np.ndarray, camera: Camera, margin: int = 2) -> np.ndarray:
    """Pixel windows (..., 4) = (top, bottom, left, right), half-open, in the image.

    The bounding box of the projected ``outline`` points (..., M, 3) plus ``margin``;
    the whole image when any point is (nearly) behind the camera, empty (top ==
    bottom) when the box misses the image.
    """
    z = camera.to_camera(outline)[..., 2]
    uv = camera.project(outline)
    behind = np.any(z < 0.05, axis=-1) | np.any(~np.isfinite(uv[..., 0]), axis=-1)
    uv = np.where(np.isfinite(uv), uv, 0.0)
    lo = np.floor(uv.min(axis=-2)).astype(int) - margin
    hi = np.ceil(uv.max(axis=-2)).astype(int) + margin + 1
    left = np.clip(lo[..., 0], 0, camera.width)
    right = np.clip(hi[..., 0], 0, camera.width)
    top = np.clip(lo[..., 1], 0, camera.height)
    bottom = np.clip(hi[..., 1], 0, camera.height)
    win = np.stack([top, bottom, left, right], axis=-1)
    win[behind] = [0, camera.height, 0, camera.width]
    empty = (win[..., 0] >= win[..., 1]) | (win[..., 2] >= win[..., 3])
    win[empty] = 0
    return win


# ------------------------------------------------------------------ the z-buffer
@dataclass
class PersonLayer:
    """The rasterised person of one frame, inside the window of its parts.

    Attributes
    ----------
    top, left : int
        Image position of the window's first row and column.
    depth : ndarray of float32, shape (h, w)
        Camera depth z of the nearest body surface, ``inf`` where there is none.
    part : ndarray of int8, shape (h, w)
        Index of the part seen at each pixel (PART_NAMES order), -1 for none.
    colour : ndarray of float32, shape (h, w, 3)
        Shaded BGR colour of the person, 0..255.
    """

    top: int
    left: int
    depth: np.ndarray
    part: np.ndarray
    colour: np.ndarray

    @property
    def window(self) -> tuple[slice, slice]:
        h, w = self.part.shape
        return slice(self.top, self.top + h), slice(self.left, self.left + w)

    def full_part_map(self, height: int, width: int) -> np.ndarray:
        """The part index map (height, width), int8, -1 off the person."""
        out = np.full((height, width), -1, np.int8)
        out[self.window] = self.part
        return out


def rasterise_person(ends_cam: np.ndarray, windows: np.ndarray, rays: np.ndarray,
                     colours: np.ndarray, light: np.ndarray,
                     radii: np.ndarray = PART_RADII, body: str = "cylinders") -> PersonLayer:
    """Ray cast the 10 tapered cylinders (or capsules) of one pose into a per-pixel
    z-buffer.

    Parameters
    ----------
    ends_cam : ndarray of shape (P, 2, 3)
        Axis endpoints of the parts in camera coordinates.
    windows : ndarray of int, shape (P, 4)
        Pixel window of each part, from :func:`pixel_windows`.
    rays : ndarray of shape (H, W, 3)
        Ray direction (x, y, 1) of every pixel, camera coordinates.
    colours : ndarray of shape (P, 3)
        BGR colour of each part, 0..255.
    light : ndarray of shape (3,)
        Unit vector towards the light, camera coordinates.
    radii : ndarray of shape (P, 2)
        Each part's radii at its two ends, metres.
    body : {"cylinders", "capsules"}
    """
    entry = capsule_entry if body == "capsules" else cylinder_entry
    used = windows[:, 0] < windows[:, 1]
    if not used.any():
        return PersonLayer(0, 0, np.full((0, 0), np.inf, np.float32),
                           np.full((0, 0), -1, np.int8), np.zeros((0, 0, 3), np.float32))
    top, left = windows[used, 0].min(), windows[used, 2].min()
    bottom, right = windows[used, 1].max(), windows[used, 3].max()
    h, w = bottom - top, right - left
    depth = np.full((h, w), np.inf, np.float32)
    part = np.full((h, w), -1, np.int8)
    colour = np.zeros((h, w, 3), np.float32)
    for p in np.flatnonzero(used):
        t0, t1, l0, l1 = windows[p]
        d = rays[t0:t1, l0:l1]
        A, B = ends_cam[p]
        t, kind = entry(d, A, B, radii[p, 0], radii[p, 1])
        sl = (slice(t0 - top, t1 - top), slice(l0 - left, l1 - left))
        closer = t < depth[sl]                      # the z-buffer test, per pixel
        if not closer.any():
            continue
        dh = d[closer]
        n = cylinder_normals(dh, t[closer], kind[closer], A, B, radii[p, 0], radii[p, 1])
        shade = lambert(n, dh, light)
        depth[sl][closer] = t[closer]
        part[sl][closer] = p
        colour[sl][closer] = shade[:, None] * colours[p]
    return PersonLayer(int(top), int(left), depth, part, colour)


def body_ends(points: np.ndarray) -> np.ndarray:
    """Part axis endpoints (..., P, 2, 3) of FK points (..., 16, 3)."""
    return points[..., PART_POINT_INDEX, :]

