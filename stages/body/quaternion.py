"""Unit quaternions in the w-first convention of the mocap clips (w, x, y, z).

Thin, vectorised wrappers over :mod:`scipy.spatial.transform`, which is
scalar-last internally.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def to_rotation(q: np.ndarray) -> Rotation:
    """Rotation from w-first quaternions of shape (..., 4) (flattened to (N, 4))."""
    q = np.asarray(q, dtype=float).reshape(-1, 4)
    return Rotation.from_quat(q[:, [1, 2, 3, 0]])


def from_rotation(r: Rotation) -> np.ndarray:
    """w-first quaternions of shape (N, 4) from a scipy Rotation."""
    q = np.atleast_2d(r.as_quat())
    return q[:, [3, 0, 1, 2]]


def to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices of shape (..., 3, 3) from w-first quaternions (..., 4).

    The quaternions need not be normalised; they are normalised first (a zero one is
    the identity). Pure numpy (many small batches: forward kinematics):

        R = I + 2 w [v]x + 2 [v]x^2,  v = (x, y, z)
    """
    w, x, y, z = np.moveaxis(normalise(q), -1, 0)
    xx, yy, zz, xy, xz, yz = x * x, y * y, z * z, x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    return np.stack([1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy),
                     2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx),
                     2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)],
                    axis=-1).reshape(*w.shape, 3, 3)


def from_matrix(m: np.ndarray) -> np.ndarray:
    """w-first unit quaternions (..., 4) from rotation matrices (..., 3, 3)."""
    m = np.asarray(m, dtype=float)
    shape = m.shape[:-2]
    return from_rotation(Rotation.from_matrix(m.reshape(-1, 3, 3))).reshape(*shape, 4)


def from_rotvec(rv: np.ndarray) -> np.ndarray:
    """w-first unit quaternions (..., 4) of rotation vectors (..., 3) (axis * angle):
    q = (cos(theta / 2), sin(theta / 2) rv / theta), with the series of
    sin(theta / 2) / theta near 0. Pure numpy, for many small batches."""
    rv = np.asarray(rv, dtype=float)
    theta = np.sqrt(np.einsum("...i,...i->...", rv, rv))
    small = theta < 1e-6
    scale = np.where(small, 0.5 - theta ** 2 / 48.0,
                     np.sin(theta / 2) / np.where(small, 1.0, theta))
    return np.concatenate([np.cos(theta / 2)[..., None], scale[..., None] * rv], axis=-1)


def about_z(angle: np.ndarray) -> np.ndarray:
    """Quaternions (..., 4) of rotations by ``angle`` radians about the local z axis."""
    angle = np.asarray(angle, dtype=float)
    q = np.zeros(angle.shape + (4,))
    q[..., 0] = np.cos(angle / 2)
    q[..., 3] = np.sin(angle / 2)
    return q


def multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of w-first quaternions, broadcasting over leading axes."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a, float), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, float), -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def normalise(q: np.ndarray) -> np.ndarray:
    """Unit quaternions; a zero quaternion becomes the identity (1, 0, 0, 0)."""
    q = np.asarray(q, dtype=float)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    out = np.where(n > 1e-12, q / np.maximum(n, 1e-12), 0.0)
    out[..., 0] = np.where(n[..., 0] > 1e-12, out[..., 0], 1.0)
    return out


def align_signs(q: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
    """Resolve the double cover: flip each quaternion onto the hemisphere of ``reference``.

    ``q`` and ``-q`` are the same rotation; regression needs one consistent choice.
    Each quaternion is negated where its dot product with the reference is negative.

    Parameters
    ----------
    q : ndarray of shape (..., 4)
    reference : ndarray broadcastable to q, default the identity (1, 0, 0, 0),
        i.e. the hemisphere w >= 0.
    """
    q = np.asarray(q, dtype=float)
    if reference is None:
        reference = np.array([1.0, 0.0, 0.0, 0.0])
    dot = np.sum(q * reference, axis=-1, keepdims=True)
    return np.where(dot < 0, -q, q)


def slerp(times: np.ndarray, q: np.ndarray, new_times: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation of w-first quaternions (T, 4) at ``new_times``."""
    from scipy.spatial.transform import Slerp
    s = Slerp(np.asarray(times, float), to_rotation(q))
    return align_signs(from_rotation(s(np.clip(new_times, times[0], times[-1]))))
