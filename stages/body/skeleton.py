"""The DeepMimic humanoid: 3D pose vector Y, forward kinematics, the 15 markers and
the 10 tapered cylinders of the body model (paper §3).

All lengths are those of ``pybullet_data/humanoid/humanoid.urdf`` loaded with
``globalScaling=0.25`` (every URDF length times 0.25), in metres. The skeleton's
local frame is Y up, +x forward (the feet point along +x) and +z to the body's right.

The pose vector (paper §3), Y in R^47::

    Y = [Xi (3), Gamma (4), theta (10 x 4)]

global position Xi (metres, world), global orientation Gamma (unit quaternion,
w first) and ten joint rotations theta, each a unit quaternion relative to its
parent link, in the order of :data:`JOINTS`. The 1-DOF knees and elbows are
rotations about their local z axis.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import quaternion as quat

SCALE = 0.25  # globalScaling of the URDF

#: The ten rotational joints of theta, in the order of the mocap rows (ankles dropped).
JOINTS = ("chest", "neck", "right_hip", "right_knee", "right_shoulder", "right_elbow",
          "left_hip", "left_knee", "left_shoulder", "left_elbow")

#: The 15 virtual markers, in the order of FORMATS.md.
MARKER_NAMES = ("pelvis", "thorax", "head", "left_shoulder", "left_elbow", "left_wrist",
                "right_shoulder", "right_elbow", "right_wrist", "left_hip", "left_knee",
                "left_ankle", "right_hip", "right_knee", "right_ankle")
MARKER_INDEX = {name: i for i, name in enumerate(MARKER_NAMES)}

#: Joint origins relative to their parent link, URDF metres times SCALE.
OFFSETS = {
    "chest": np.array([0.0, 0.944604, 0.0]) * SCALE,
    "neck": np.array([0.0, 0.895576, 0.0]) * SCALE,
    "right_hip": np.array([0.0, 0.0, 0.339548]) * SCALE,
    "right_knee": np.array([0.0, -1.686184, 0.0]) * SCALE,
    "right_ankle": np.array([0.0, -1.639480, 0.0]) * SCALE,
    "right_shoulder": np.array([-0.096200, 0.974000, 0.732440]) * SCALE,
    "right_elbow": np.array([0.0, -1.099152, 0.0]) * SCALE,
    "right_wrist": np.array([0.0, -1.035788, 0.0]) * SCALE,
    "left_hip": np.array([0.0, 0.0, -0.339548]) * SCALE,
    "left_knee": np.array([0.0, -1.686184, 0.0]) * SCALE,
    "left_ankle": np.array([0.0, -1.639480, 0.0]) * SCALE,
    "left_shoulder": np.array([-0.096200, 0.974000, -0.732440]) * SCALE,
    "left_elbow": np.array([0.0, -1.099152, 0.0]) * SCALE,
    "left_wrist": np.array([0.0, -1.035788, 0.0]) * SCALE,
}
HEAD_CENTRE = np.array([0.0, 0.7, 0.0]) * SCALE   # neck link's head sphere centre (0.175 m)
HEAD_RADIUS = 0.41 * SCALE                          # the head sphere's radius
HEAD_TOP = HEAD_CENTRE + np.array([0.0, HEAD_RADIUS, 0.0])

Y_DIM = 47
XI = slice(0, 3)
GAMMA = slice(3, 7)
THETA = slice(7, 47)
#: Joints whose left/right roles swap in a mirror image.
MIRROR_JOINTS = tuple(j.replace("left", "@").replace("right", "left").replace("@", "right")
                      for j in JOINTS)


def theta_slice(joint: str) -> slice:
    """Slice of Y holding the quaternion of ``joint``."""
    k = JOINTS.index(joint)
    return slice(7 + 4 * k, 11 + 4 * k)


# --------------------------------------------------------------------------- parts
#: The ten body parts of the 2D and 3D models.
PART_NAMES = ("torso", "head", "left_upper_arm", "left_lower_arm", "right_upper_arm",
              "right_lower_arm", "left_thigh", "left_shin", "right_thigh", "right_shin")
#: Each part's axis runs from a proximal to a distal point, named in :func:`body_points`.
PART_AXES = (("pelvis", "thorax"), ("thorax", "head_top"),
             ("left_shoulder", "left_elbow"), ("left_elbow", "left_wrist"),
             ("right_shoulder", "right_elbow"), ("right_elbow", "right_wrist"),
             ("left_hip", "left_knee"), ("left_knee", "left_ankle"),
             ("right_hip", "right_knee"), ("right_knee", "right_ankle"))
#: Tapered-cylinder radii (proximal, distal) in metres: the URDF's collision spheres
#: and capsules (root 0.36, chest 0.44, head 0.41, thigh 0.22, shin 0.20, upper arm
#: 0.18, forearm 0.16, wrist 0.16; times SCALE). The head cylinder runs from the neck
#: joint to the top of the head sphere, narrowing at the neck.
PART_RADII = np.array([[0.36, 0.44], [0.26, 0.41], [0.18, 0.16], [0.16, 0.16],
                       [0.18, 0.16], [0.16, 0.16], [0.22, 0.20], [0.20, 0.18],
                       [0.22, 0.20], [0.20, 0.18]]) * SCALE
#: Parts that mirror into each other (left <-> right).
PART_MIRROR = (0, 1, 4, 5, 2, 3, 8, 9, 6, 7)
N_PARTS = len(PART_NAMES)

#: Names of the points returned by :func:`body_points`: the 15 markers, then head_top.
POINT_NAMES = MARKER_NAMES + ("head_top",)
_POINT_INDEX = {name: i for i, name in enumerate(POINT_NAMES)}
PART_POINT_INDEX = np.array([[_POINT_INDEX[a], _POINT_INDEX[b]] for a, b in PART_AXES])


@dataclass(frozen=True)
class Kinematics:
    """Result of forward kinematics for N poses.

    Attributes
    ----------
    points : ndarray of shape (N, 16, 3)
        World positions of the 15 markers (FORMATS.md order) and the head top.
    rotations : dict of str to ndarray of shape (N, 3, 3)
        World rotation of each link frame ("root", "chest", "neck", each limb link).
    """

    points: np.ndarray
    rotations: dict

    @property
    def markers(self) -> np.ndarray:
        """The 15 markers, shape (N, 15, 3), metres."""
        return self.points[:, :15]


def _nominal_lengths() -> np.ndarray:
    y = rest_pose()[None]
    pts = forward_kinematics(y).points[0]
    return np.linalg.norm(pts[PART_POINT_INDEX[:, 1]] - pts[PART_POINT_INDEX[:, 0]], axis=-1)


def rest_pose(n: int = 1) -> np.ndarray:
    """The rest pose (all rotations identity, pelvis at the origin); shape (47,) or (n, 47)."""
    y = np.zeros((n, Y_DIM))
    y[:, 3::4] = 1.0  # the w of Gamma and of every joint quaternion
    return y[0] if n == 1 else y


def forward_kinematics(Y: np.ndarray) -> Kinematics:
    """Markers and link frames of poses Y.

    Each joint origin is its parent's origin plus the parent's rotation applied to
    the URDF offset; each link's rotation is its parent's times the joint quaternion.

    Parameters
    ----------
    Y : ndarray of shape (N, 47) or (47,)

    Returns
    -------
    Kinematics
    """
    Y = np.atleast_2d(np.asarray(Y, dtype=float))
    if Y.shape[-1] != Y_DIM:
        raise ValueError(f"pose vectors must have {Y_DIM} entries, got {Y.shape[-1]}")
    n = Y.shape[0]
    mats = quat.to_matrix(Y[:, 3:].reshape(n, 1 + len(JOINTS), 4))    # Gamma, then joints
    rot = {"root": mats[:, 0]}
    local = {j: mats[:, 1 + k] for k, j in enumerate(JOINTS)}
    pos = {"pelvis": Y[:, XI]}

    def child(parent_pos, parent_rot, offset):
        return parent_pos + parent_rot @ offset

    pos["thorax_chest"] = child(pos["pelvis"], rot["root"], OFFSETS["chest"])
    rot["chest"] = rot["root"] @ local["chest"]
    pos["thorax"] = child(pos["thorax_chest"], rot["chest"], OFFSETS["neck"])
    rot["neck"] = rot["chest"] @ local["neck"]
    pos["head"] = child(pos["thorax"], rot["neck"], HEAD_CENTRE)
    pos["head_top"] = child(pos["thorax"], rot["neck"], HEAD_TOP)
    for side in ("left", "right"):
        hip, knee, sh, el = (f"{side}_hip", f"{side}_knee", f"{side}_shoulder",
                             f"{side}_elbow")
        pos[hip] = child(pos["pelvis"], rot["root"], OFFSETS[hip])
        rot[hip] = rot["root"] @ local[hip]
        pos[knee] = child(pos[hip], rot[hip], OFFSETS[knee])
        rot[knee] = rot[hip] @ local[knee]
        pos[f"{side}_ankle"] = child(pos[knee], rot[knee], OFFSETS[f"{side}_ankle"])
        pos[sh] = child(pos["thorax_chest"], rot["chest"], OFFSETS[sh])
        rot[sh] = rot["chest"] @ local[sh]
        pos[el] = child(pos[sh], rot[sh], OFFSETS[el])
        rot[el] = rot[sh] @ local[el]
        pos[f"{side}_wrist"] = child(pos[el], rot[el], OFFSETS[f"{side}_wrist"])
    points = np.stack([pos[name] for name in POINT_NAMES], axis=1)
    assert points.shape == (n, 16, 3)
    return Kinematics(points=points, rotations=rot)


def part_endpoints(points: np.ndarray) -> np.ndarray:
    """Proximal and distal axis points of the 10 parts.

    Parameters
    ----------
    points : ndarray of shape (..., 16, 3) or (..., 16, 2)
        From :func:`forward_kinematics` (or their projections).

    Returns
    -------
    ndarray of shape (..., 10, 2, D)
    """
    return points[..., PART_POINT_INDEX, :]


def lowest_ankle(points: np.ndarray) -> np.ndarray:
    """World height (y, FORMATS.md's up axis) of the lower of the two ankles.

    Parameters
    ----------
    points : ndarray of shape (..., 16, 3)
        From :func:`forward_kinematics`, world frame.

    Returns
    -------
    ndarray of shape (...,)
    """
    ankles = [MARKER_INDEX["left_ankle"], MARKER_INDEX["right_ankle"]]
    return points[..., ankles, 1].min(axis=-1)


#: M = diag(1, 1, -1) on a w-first quaternion: M R M is (w, -x, -y, z).
_REFLECT_Z = np.array([1.0, -1.0, -1.0, 1.0])


def mirror_pose(Y: np.ndarray) -> np.ndarray:
    """Left-right mirror image of poses Y across the world plane z = 0.

    A reflection M = diag(1, 1, -1) maps a rotation R to M R M, i.e. the quaternion
    (w, x, y, z) to (w, -x, -y, z); the left and right joints swap roles. The
    humanoid is left-right symmetric, so the mirrored pose is a valid pose whose
    markers are the reflected markers with left and right names swapped.

    Parameters
    ----------
    Y : ndarray of shape (N, 47)
    """
    Y = np.asarray(Y, dtype=float)
    out = Y.copy()
    out[..., 2] = -Y[..., 2]
    out[..., GAMMA] = Y[..., GAMMA] * _REFLECT_Z
    out[..., THETA] = mirrored_joints(Y)
    return out


def mirrored_joints(Y: np.ndarray) -> np.ndarray:
    """The joint quaternions (..., 40) of the left-right mirror image of poses Y
    (..., 47): each joint takes its mirror joint's rotation reflected, M theta M with
    M = diag(1, 1, -1) (see :func:`mirror_pose`)."""
    Y = np.asarray(Y, dtype=float)
    out = np.empty_like(Y)
    for j, m in zip(JOINTS, MIRROR_JOINTS):
        out[..., theta_slice(m)] = Y[..., theta_slice(j)] * _REFLECT_Z
    return out[..., THETA]


#: Marker order under a left-right mirror.
MARKER_MIRROR = tuple(MARKER_INDEX[n.replace("left", "@").replace("right", "left")
                                    .replace("@", "right")] for n in MARKER_NAMES)

#: Nominal part lengths (metres) in the rest pose, shape (10,).
PART_LENGTHS = _nominal_lengths()
