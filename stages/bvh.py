"""Biovision Hierarchy (BVH) motion text of pose vectors Y, for Blender and friends.

The BVH skeleton is the DeepMimic humanoid exactly as :func:`stages.body.skeleton.
forward_kinematics` moves it: the root at the pelvis and the ten rotational joints of
theta, each a BVH ``JOINT`` named as in :data:`~stages.body.skeleton.JOINTS`::

    pelvis (ROOT)
    ├── chest
    │   ├── neck ──────────── End Site: head (HEAD_CENTRE, 0.175 m along the neck's +y)
    │   ├── right_shoulder ── right_elbow ── End Site: right_wrist
    │   └── left_shoulder ─── left_elbow ─── End Site: left_wrist
    ├── right_hip ── right_knee ── End Site: right_ankle
    └── left_hip ─── left_knee ─── End Site: left_ankle

Every one of the 15 markers (FORMATS.md) is a joint origin or an End Site
(:data:`MARKER_SITES`): ``thorax`` is the neck joint's origin, ``head``, the wrists and
the ankles are End Sites. The wrists are fixed and the ankles are not part of Y, so
they carry no channels.

Conventions
-----------
- **Units: centimetres** (:data:`UNITS_PER_METRE` = 100) for OFFSETs and the root's
  position channels; the world frame of FORMATS.md (right-handed, Y up), unchanged.
  Blender's importer converts Y up to its Z up and takes a scale option (0.01 gives
  metres).
- **Rotation channels are Euler angles in degrees, intrinsic, in the declared channel
  order**: ``Zrotation Yrotation Xrotation`` means R_local = Rz(z) @ Ry(y) @ Rx(x).
  The root uses YXZ (:data:`ROOT_ORDER`, the heading about world +Y outermost), after
  ``Xposition Yposition Zposition``; the shoulders XYZ (:data:`SHOULDER_ORDER`); every
  other joint ZYX (:data:`JOINT_ORDER`; the knees and elbows, rotations about z, become
  (angle, 0, 0)). The orders keep the middle angle away from ±90° (gimbal lock) on the
  embedded mocap clips: at most 80° at the shoulders, 72° neck, 65° root, 55° hips.
- A joint's world rotation is its parent's times R_local; its world origin is the
  parent's origin plus the parent's world rotation applied to its OFFSET; the root's
  origin is its position channels. This is forward_kinematics' rule, so a BVH reader
  recovers the markers (tested to < 1e-3 mm).
- Angles are made continuous over frames (the equivalent Euler triple and the 360°
  turn closest to the previous frame), so curves do not jump at ±180°.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from .body.skeleton import GAMMA, HEAD_CENTRE, JOINTS, OFFSETS, XI, Y_DIM, theta_slice

UNITS_PER_METRE = 100.0   # BVH lengths are centimetres
ROOT_ORDER = "YXZ"        # the root's intrinsic rotation order (heading outermost)
SHOULDER_ORDER = "XYZ"    # the shoulders' (abduction outermost)
JOINT_ORDER = "ZYX"       # every other joint's intrinsic rotation order
ROOT_NAME = "pelvis"


@dataclass(frozen=True, eq=False)
class BvhJoint:
    """One BVH joint.

    Attributes
    ----------
    name : str
        ``pelvis`` for the root, else a name of :data:`~stages.body.skeleton.JOINTS`.
    offset : ndarray of shape (3,)
        Origin in the parent's frame, metres.
    order : str
        Intrinsic Euler order of the rotation channels, e.g. ``"ZYX"``.
    children : tuple of BvhJoint
    end_site : ndarray of shape (3,) or None
        The End Site (a leaf point) in this joint's frame, metres.
    """

    name: str
    offset: np.ndarray
    order: str = JOINT_ORDER
    children: tuple = ()
    end_site: np.ndarray | None = field(default=None)


def skeleton() -> BvhJoint:
    """The BVH hierarchy of the DeepMimic humanoid (metres; see the module docstring)."""
    def limb(side: str, upper: str, lower: str, end: str) -> BvhJoint:
        lower_joint = BvhJoint(f"{side}_{lower}", OFFSETS[f"{side}_{lower}"],
                               end_site=OFFSETS[f"{side}_{end}"])
        order = SHOULDER_ORDER if upper == "shoulder" else JOINT_ORDER
        return BvhJoint(f"{side}_{upper}", OFFSETS[f"{side}_{upper}"], order=order,
                        children=(lower_joint,))

    neck = BvhJoint("neck", OFFSETS["neck"], end_site=HEAD_CENTRE)
    chest = BvhJoint("chest", OFFSETS["chest"],
                     children=(neck, limb("right", "shoulder", "elbow", "wrist"),
                               limb("left", "shoulder", "elbow", "wrist")))
    return BvhJoint(ROOT_NAME, np.zeros(3), order=ROOT_ORDER,
                    children=(chest, limb("right", "hip", "knee", "ankle"),
                              limb("left", "hip", "knee", "ankle")))


#: Where each of the 15 markers is in the BVH: (joint name, "origin" or "end_site").
MARKER_SITES = {
    "pelvis": ("pelvis", "origin"), "thorax": ("neck", "origin"),
    "head": ("neck", "end_site"),
    **{f"{s}_{j}": (f"{s}_{j}", "origin") for s in ("left", "right")
       for j in ("shoulder", "elbow", "hip", "knee")},
    **{f"{s}_wrist": (f"{s}_elbow", "end_site") for s in ("left", "right")},
    **{f"{s}_ankle": (f"{s}_knee", "end_site") for s in ("left", "right")},
}


def joints_in_order(root: BvhJoint) -> list[BvhJoint]:
    """The joints depth first, as declared in HIERARCHY (the order of MOTION columns)."""
    out = [root]
    for c in root.children:
        out += joints_in_order(c)
    return out


def _channel_names(joint: BvhJoint, is_root: bool) -> list[str]:
    rot = [f"{axis}rotation" for axis in joint.order]
    return (["Xposition", "Yposition", "Zposition"] + rot) if is_root else rot


def _vec(v: np.ndarray) -> str:
    return " ".join(f"{x * UNITS_PER_METRE:.6f}" for x in v)


def _joint_lines(joint: BvhJoint, depth: int, is_root: bool) -> list[str]:
    pad, inner = "\t" * depth, "\t" * (depth + 1)
    channels = _channel_names(joint, is_root)
    lines = [f"{pad}{'ROOT' if is_root else 'JOINT'} {joint.name}", f"{pad}{{",
             f"{inner}OFFSET {_vec(joint.offset)}",
             f"{inner}CHANNELS {len(channels)} {' '.join(channels)}"]
    for c in joint.children:
        lines += _joint_lines(c, depth + 1, False)
    if joint.end_site is not None:
        lines += [f"{inner}End Site", f"{inner}{{", f"{inner}\tOFFSET {_vec(joint.end_site)}",
                  f"{inner}}}"]
    return lines + [f"{pad}}}"]


def hierarchy_text(root: BvhJoint | None = None) -> str:
    """The ``HIERARCHY`` section (offsets in centimetres), ending in a newline."""
    root = root or skeleton()
    return "\n".join(["HIERARCHY"] + _joint_lines(root, 0, True)) + "\n"


def local_quaternions(Y: np.ndarray) -> dict[str, np.ndarray]:
    """Each BVH joint's rotation relative to its parent, w-first.

    Parameters
    ----------
    Y : ndarray of shape (T, 47)

    Returns
    -------
    dict of str to ndarray of shape (T, 4)
        ``pelvis`` -> Gamma, each joint of theta -> its quaternion.
    """
    Y = np.atleast_2d(np.asarray(Y, dtype=float))
    out = {ROOT_NAME: Y[:, GAMMA]}
    out.update({j: Y[:, theta_slice(j)] for j in JOINTS})
    return out


def continuous_euler(angles: np.ndarray) -> np.ndarray:
    """Make Tait-Bryan angle triples continuous over frames, rotations unchanged.

    (a, b, c) and (a + 180, 180 - b, c + 180) are the same rotation for any three
    distinct axes, and each angle may turn by 360; per frame the equivalent closest
    (L2) to the previous frame's is kept.

    Parameters
    ----------
    angles : ndarray of shape (T, 3)
        Degrees, as from ``Rotation.as_euler``.

    Returns
    -------
    ndarray of shape (T, 3)
    """
    out = np.array(angles, dtype=float)
    for t in range(1, len(out)):
        prev = out[t - 1]
        a, b, c = out[t]
        candidates = np.array([[a, b, c], [a + 180.0, 180.0 - b, c + 180.0]])
        candidates += 360.0 * np.round((prev - candidates) / 360.0)
        out[t] = candidates[np.argmin(np.linalg.norm(candidates - prev, axis=1))]
    return out


def euler_channels(q: np.ndarray, order: str) -> np.ndarray:
    """Intrinsic Euler angles (degrees) of w-first quaternions, continuous over frames.

    Parameters
    ----------
    q : ndarray of shape (T, 4)
        Need not be unit (normalised, as forward kinematics does).
    order : str
        Upper-case intrinsic order, e.g. ``"ZYX"``: R = Rz @ Ry @ Rx.

    Returns
    -------
    ndarray of shape (T, 3)
        The angles in the order of ``order``.
    """
    q = np.asarray(q, dtype=float)
    r = Rotation.from_quat(q[:, [1, 2, 3, 0]])
    with warnings.catch_warnings():  # gimbal lock: still an exact decomposition
        warnings.simplefilter("ignore", UserWarning)
        return continuous_euler(r.as_euler(order, degrees=True))


def motion_channels(Y: np.ndarray, root: BvhJoint | None = None) -> np.ndarray:
    """The MOTION values of each frame, in the column order of the HIERARCHY.

    Parameters
    ----------
    Y : ndarray of shape (T, 47)

    Returns
    -------
    ndarray of shape (T, 6 + 3 * 10)
        Root position (cm) and rotation (degrees), then each joint's rotation.
    """
    Y = np.atleast_2d(np.asarray(Y, dtype=float))
    if Y.shape[-1] != Y_DIM:
        raise ValueError(f"pose vectors must have {Y_DIM} entries, got {Y.shape[-1]}")
    root = root or skeleton()
    local = local_quaternions(Y)
    cols = [Y[:, XI] * UNITS_PER_METRE]
    cols += [euler_channels(local[j.name], j.order) for j in joints_in_order(root)]
    return np.concatenate(cols, axis=1)


def bvh_text(Y: np.ndarray, fps: float) -> str:
    """The whole BVH file of poses Y at ``fps`` frames per second.

    Parameters
    ----------
    Y : ndarray of shape (T, 47)
        World pose vectors (metres, Y up).
    fps : float
        Positive.

    Returns
    -------
    str
        HIERARCHY (centimetres) and MOTION (one line per frame).
    """
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    root = skeleton()
    values = motion_channels(Y, root)
    rows = "\n".join(" ".join(f"{v:.6f}" for v in row) for row in values)
    return (hierarchy_text(root) + f"MOTION\nFrames: {len(values)}\n"
            f"Frame Time: {1.0 / fps:.8f}\n" + rows + "\n")
