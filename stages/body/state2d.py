"""The 2D body state X = {X_1..X_10}, X_i in R^5 (paper §3).

Each part is a trapezoid in the image, the projection of its tapered cylinder::

    X_i = (u, v, phi, s, f)

- (u, v): pixel position of the midpoint of the projected axis,
- phi: image rotation of the axis, proximal to distal, atan2(dv, du) in radians,
- s: scale, pixels per metre at the part's depth (fy / z of its centre),
- f: foreshortening, projected axis length / (s * nominal length), in [0, ~1].

From X and the nominal part lengths the projected axis endpoints are recovered,
which is how every later stage (MoE features, depth) reads X.
"""
from __future__ import annotations

import numpy as np

from .camera import Camera
from .skeleton import N_PARTS, PART_LENGTHS, PART_RADII, forward_kinematics, part_endpoints

STATE_DIM = 5
U, V, PHI, SCALE, FORESHORTENING = range(5)


def states_from_endpoints(endpoints: np.ndarray, scales: np.ndarray,
                          lengths: np.ndarray = PART_LENGTHS) -> np.ndarray:
    """Part states from projected axis endpoints.

    Parameters
    ----------
    endpoints : ndarray of shape (..., P, 2, 2)
        Proximal and distal pixel positions of each part's axis.
    scales : ndarray of shape (..., P)
        Pixels per metre at each part's depth.
    lengths : ndarray of shape (P,)
        Nominal 3D part lengths in metres.

    Returns
    -------
    ndarray of shape (..., P, 5)
    """
    a, b = endpoints[..., 0, :], endpoints[..., 1, :]
    d = b - a
    X = np.empty(endpoints.shape[:-2] + (STATE_DIM,))
    X[..., :2] = 0.5 * (a + b)
    X[..., PHI] = np.arctan2(d[..., 1], d[..., 0])
    X[..., SCALE] = scales
    X[..., FORESHORTENING] = np.linalg.norm(d, axis=-1) / (scales * lengths)
    return X


def endpoints_from_states(X: np.ndarray, lengths: np.ndarray = PART_LENGTHS) -> np.ndarray:
    """Projected axis endpoints (..., P, 2, 2) of part states X (..., P, 5)."""
    half = 0.5 * X[..., SCALE] * X[..., FORESHORTENING] * lengths
    d = np.stack([np.cos(X[..., PHI]), np.sin(X[..., PHI])], axis=-1) * half[..., None]
    c = X[..., :2]
    return np.stack([c - d, c + d], axis=-2)


def states_from_pose(Y: np.ndarray, camera: Camera) -> np.ndarray:
    """The true 2D state X (N, 10, 5) of poses Y (N, 47) seen by ``camera``.

    The axis endpoints are projected with the camera (distortion included); the
    scale is fy over the depth of the 3D axis midpoint.
    """
    ends3d = part_endpoints(forward_kinematics(Y).points)            # (N, P, 2, 3)
    ends2d = camera.project(ends3d)
    z = camera.to_camera(ends3d.mean(axis=-2))[..., 2]
    return states_from_endpoints(ends2d, camera.K[1, 1] / z)


def markers2d_from_states(X: np.ndarray) -> np.ndarray:
    """The 15 markers' pixels (..., 15, 2) implied by part states X (..., 10, 5).

    Joints shared by two parts (thorax, elbows, knees) are the mean of the two
    parts' endpoints; the head marker lies on the head axis at the head centre's
    fraction of its length.
    """
    from .skeleton import HEAD_CENTRE, HEAD_TOP, MARKER_INDEX, PART_AXES, POINT_NAMES
    e = endpoints_from_states(X)                                     # (..., 10, 2, 2)
    sums = {}
    for p, (a, b) in enumerate(PART_AXES):
        for name, pt in ((a, e[..., p, 0, :]), (b, e[..., p, 1, :])):
            sums.setdefault(name, []).append(pt)
    out = np.empty(X.shape[:-2] + (15, 2))
    for name, pts in sums.items():
        if name in MARKER_INDEX:
            out[..., MARKER_INDEX[name], :] = np.mean(pts, axis=0)
    k = HEAD_CENTRE[1] / HEAD_TOP[1]
    out[..., MARKER_INDEX["head"], :] = e[..., 1, 0, :] + k * (e[..., 1, 1, :] - e[..., 1, 0, :])
    return out


def part_corners_of(x: np.ndarray, part) -> np.ndarray:
    """Corners (..., 4, 2) of the trapezoids of part states x (..., 5), of parts
    ``part`` (an int, or an int array of shape (...,)): c - h a - r0 n, c + h a - r1 n,
    c + h a + r1 n, c - h a + r0 n (a the axis, n its normal, h the half length)."""
    x = np.asarray(x, float)
    a = np.stack([np.cos(x[..., 2]), np.sin(x[..., 2])], axis=-1)        # (..., 2)
    n = np.stack([-a[..., 1], a[..., 0]], axis=-1)
    h = (0.5 * x[..., 3] * x[..., 4] * PART_LENGTHS[part])[..., None]
    r0 = (x[..., 3] * PART_RADII[part, 0])[..., None]
    r1 = (x[..., 3] * PART_RADII[part, 1])[..., None]
    c = x[..., :2]
    return np.stack([c - h * a - r0 * n, c + h * a - r1 * n, c + h * a + r1 * n,
                     c - h * a + r0 * n], axis=-2)


def part_corners(X: np.ndarray) -> np.ndarray:
    """Corners (10, 4, 2) of the trapezoids of a configuration X (10, 5)."""
    return part_corners_of(X, np.arange(N_PARTS))


def states_from_markers2d(markers2d: np.ndarray, scale: float) -> np.ndarray:
    """Part states (10, 5) from the 15 markers' pixels (15, 2), at one ``scale`` (pixels
    per metre) for every part; the inverse of :func:`markers2d_from_states` for a
    person at one depth.

    Each part's axis runs between its two markers (the head's from the thorax through
    the head marker, which lies at the head centre's fraction of the axis, to the head
    top); f is its pixel length over ``scale`` times the nominal length. A part with a
    missing (NaN) marker gets NaN.
    """
    from .skeleton import HEAD_CENTRE, HEAD_TOP, MARKER_INDEX, PART_AXES
    m = np.asarray(markers2d, float)
    ends = np.full((N_PARTS, 2, 2), np.nan)
    for p, (a, b) in enumerate(PART_AXES):
        if b == "head_top":
            thorax, head = m[MARKER_INDEX[a]], m[MARKER_INDEX["head"]]
            ends[p] = [thorax, thorax + (head - thorax) * HEAD_TOP[1] / HEAD_CENTRE[1]]
        else:
            ends[p] = [m[MARKER_INDEX[a]], m[MARKER_INDEX[b]]]
    X = states_from_endpoints(ends, np.full(N_PARTS, float(scale)))
    X[~np.all(np.isfinite(X), axis=1)] = np.nan
    return X
