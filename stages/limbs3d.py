"""Re-seating whole limbs of a tracked 3D pose on the image, from a library of the train
clips' limb configurations.

The image fit of the tracker (:func:`stages.fit2d.refine_to_image`) is local: an arm
that the proposals put down by the body while the image shows it raised stays down, the
silhouette's raised arm left uncovered. Here each of the four limbs (upper and lower
arm, upper and lower leg) is tried, with the rest of the body held fixed, in every
configuration of a small library learned from the train clips, and takes the one under
which the frame's likelihood is highest (block coordinate ascent over the limbs, like
the 2D stage's :func:`stages.union2d.union_block_map`):

    theta_B <- argmax_{theta_B in L_B u {theta_B}} log phi(I | Y with theta_B)

for the limbs B in turn, ``sweeps`` times. The library L_B of a limb is the set of its
two joint rotations (shoulder and elbow, hip and knee) seen in the train clips and
their mirror images, thinned by k-means on where the limb's two distal joints are
relative to its root joint, so that it spans the limb's range of motion evenly.
Nothing here depends on the renderer: only the likelihood of the image is read.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from .ascent import block_ascent
from .body.skeleton import (MARKER_INDEX, PART_AXES, Y_DIM, forward_kinematics, mirror_pose,
                            rest_pose, theta_slice)

#: The four limbs: their two joints (root first) and the markers of their two distal ends.
LIMBS = {
    "left_arm": (("left_shoulder", "left_elbow"), ("left_elbow", "left_wrist")),
    "right_arm": (("right_shoulder", "right_elbow"), ("right_elbow", "right_wrist")),
    "left_leg": (("left_hip", "left_knee"), ("left_knee", "left_ankle")),
    "right_leg": (("right_hip", "right_knee"), ("right_knee", "right_ankle")),
}


#: The parts (indices into PART_NAMES) that a limb's two joints move: those whose axes
#: run from each joint to its distal marker (upper and lower arm, thigh and shin).
LIMB_PARTS = {limb: tuple(PART_AXES.index(axis) for axis in zip(joints, distal))
              for limb, (joints, distal) in LIMBS.items()}


def limb_columns(limb: str) -> np.ndarray:
    """The pose-vector columns (8,) of a limb's two joint quaternions."""
    return np.concatenate([np.arange(Y_DIM)[theta_slice(j)] for j in LIMBS[limb][0]])


def limb_library(poses: np.ndarray, size: int, seed: int = 0) -> dict[str, np.ndarray]:
    """The limb configurations of train poses, thinned to ``size`` per limb.

    Parameters
    ----------
    poses : ndarray of shape (N, 47)
        The train clips' poses; their mirror images are added.
    size : int
        Configurations kept per limb (all, if there are fewer distinct ones).

    Returns
    -------
    dict limb -> ndarray of shape (L, 8): the limb's two joint quaternions per entry.
    """
    from sklearn.cluster import KMeans

    poses = np.concatenate([poses, mirror_pose(poses)])
    library = {}
    for limb, (_, ends) in LIMBS.items():
        cols = limb_columns(limb)
        configs = np.unique(np.round(poses[:, cols], 6), axis=0)
        # where the limb's distal joints are with every other joint at rest
        Y = np.tile(rest_pose(), (len(configs), 1))
        Y[:, cols] = configs
        markers = forward_kinematics(Y).markers
        where = np.concatenate([markers[:, MARKER_INDEX[m]] for m in ends], axis=1)  # (n, 6)
        if len(configs) <= size:
            library[limb] = configs
            continue
        km = KMeans(size, n_init=1, random_state=seed).fit(where)
        # each cluster's member nearest its centre: a configuration that was seen
        d = np.linalg.norm(where[None] - km.cluster_centers_[:, None], axis=-1)   # (k, n)
        library[limb] = configs[np.unique(d.argmin(axis=1))]
    return library


def reseat_limbs(Y: np.ndarray, library: dict[str, np.ndarray],
                 log_likelihood: Callable[[np.ndarray, tuple], np.ndarray],
                 sweeps: int = 2) -> np.ndarray:
    """Block coordinate ascent of a frame's likelihood over the limbs' configurations.

    Parameters
    ----------
    Y : ndarray of shape (47,)
        The pose to start from (world).
    library : :func:`limb_library`
    log_likelihood : callable ``(Y (n, 47), parts) -> (n,)``
        The frame's log phi(I | Y) (and any pose prior) of candidates that differ from
        Y[0] only in the parts ``parts`` (:data:`LIMB_PARTS` of the limb tried), which
        it may use to score only those (:mod:`stages.part_likelihood`) or ignore.
    sweeps : int
        Passes over the four limbs.

    Returns
    -------
    ndarray of shape (47,): the pose, each limb in its best configuration (the one it
    had, when no library entry scores higher).

    A limb is not tried again while no limb has changed since it was last tried (the
    same candidates would score the same; :func:`stages.ascent.block_ascent`), so a
    converged sweep costs nothing.
    """
    y = np.array(Y, float)

    def improve(limb: str) -> bool:
        nonlocal y
        cand = np.repeat(y[None], len(library[limb]) + 1, axis=0)
        cand[1:, limb_columns(limb)] = library[limb]                # row 0: as it is
        best = int(np.argmax(log_likelihood(cand, LIMB_PARTS[limb])))
        y = cand[best]
        return best > 0

    block_ascent(list(library), sweeps, improve)
    return y
