"""Re-seating whole limbs on the image (stages.limbs3d): the library, the block ascent
against brute-force enumeration, and a misplaced arm put back on a rendered frame."""
import itertools

import numpy as np

from stages import chamfer, limbs3d, mocap
from stages.body import quaternion as quat
from stages.body.skeleton import MARKER_INDEX, forward_kinematics, mirror_pose, rest_pose


def elbow_poses(angles: np.ndarray) -> np.ndarray:
    """Rest poses with the right elbow bent by each angle (rad)."""
    Y = np.tile(rest_pose(), (len(angles), 1))
    Y[:, limbs3d.limb_columns("right_arm")[4:]] = quat.about_z(angles)
    return Y


def test_library_keeps_seen_configurations_spread_over_the_range():
    Y = elbow_poses(np.linspace(0.0, 2.0, 41))
    lib = limbs3d.limb_library(Y, size=5)
    assert set(lib) == set(limbs3d.LIMBS)
    seen = np.concatenate([Y, mirror_pose(Y)])
    for limb, configs in lib.items():
        cols = limbs3d.limb_columns(limb)
        assert configs.shape[1] == 8 and 1 <= len(configs) <= 5
        # every entry is a configuration of the train poses (or of their mirror images)
        d = np.abs(configs[:, None] - seen[None, :, cols]).max(axis=-1).min(axis=1)
        assert d.max() < 1e-6, (limb, d)
    # the right arm's 41 bends thinned to 5, spread over 0..2 rad (not bunched)
    w, z = lib["right_arm"][:, 4], lib["right_arm"][:, 7]
    angles = np.sort(2 * np.arctan2(z, w))
    assert len(angles) == 5 and angles[0] < 0.4 and angles[-1] > 1.6
    assert np.diff(angles).min() > 0.2, angles
    # the left arm learns the bends from the mirror images; a leg with one configuration
    # keeps just that one
    assert len(lib["left_arm"]) == 5 and len(lib["left_leg"]) == 1


def test_block_ascent_finds_the_brute_force_best_of_independent_limbs():
    # a likelihood that is a sum of one term per limb (its distal end near a target):
    # one sweep of the block ascent must reach the best of all combinations
    rng = np.random.default_rng(0)
    clips = np.concatenate([c.Y for c in mocap.read_default_clips()
                            if c.action == "dancing" and c.split == "train"])
    library = {k: v[rng.choice(len(v), 6, replace=False)]
               for k, v in limbs3d.limb_library(clips, size=30).items()}
    start = rest_pose()
    ends = ("right_wrist", "left_wrist", "right_ankle", "left_ankle")
    targets = {m: rng.normal(0, 0.3, 3) + forward_kinematics(start[None]).markers[0,
               MARKER_INDEX[m]] for m in ends}

    def log_lik(Y: np.ndarray, parts=None) -> np.ndarray:
        M = forward_kinematics(Y).markers
        return -sum(np.sum((M[:, MARKER_INDEX[m]] - targets[m]) ** 2, axis=1) for m in ends)

    got = limbs3d.reseat_limbs(start, library, log_lik, sweeps=1)
    # brute force: every limb in one of its 6 entries or as it was (7^4 poses)
    choices = [np.vstack([start[limbs3d.limb_columns(k)], v]) for k, v in library.items()]
    cand = np.repeat(start[None], 7 ** 4, axis=0)
    for n, combo in enumerate(itertools.product(range(7), repeat=4)):
        for (k, c), i in zip(zip(library, choices), combo):
            cand[n, limbs3d.limb_columns(k)] = c[i]
    best = cand[np.argmax(log_lik(cand))]
    np.testing.assert_allclose(got, best)
    assert log_lik(got[None])[0] > log_lik(start[None])[0]
    # from the optimum nothing moves: the first sweep tries each limb once, the second
    # tries none (no limb changed since)
    calls = []
    again = limbs3d.reseat_limbs(got, library, lambda Y, parts: calls.append(1) or log_lik(Y),
                                 sweeps=2)
    np.testing.assert_array_equal(again, got)
    assert len(calls) == 4


def test_a_misplaced_arm_is_reseated_on_the_rendered_frame(rendered):
    # the true pose with its right arm raised overhead: the Chamfer likelihood takes the
    # arm back down where the image has it, from a library of the true configuration
    # among dancing arms; the other limbs keep theirs
    Y, cam, cf = rendered
    cols = limbs3d.limb_columns("right_arm")
    dance = mocap.read_clip(mocap.clip_path("humanoid3d_dance_a")).Y
    arms = limbs3d.limb_library(dance, size=20)["right_arm"]
    start = Y.copy()
    start[cols[:4]] = quat.multiply(Y[cols[:4]], quat.from_rotvec(np.array([0.0, 0.0, 2.5])))
    wrist = MARKER_INDEX["right_wrist"]
    moved = np.linalg.norm(forward_kinematics(start[None]).markers[0, wrist]
                           - forward_kinematics(Y[None]).markers[0, wrist])
    assert moved > 0.4                                  # the hand 40 cm and more away
    library = {"right_arm": np.vstack([arms, Y[cols]])}

    def log_lik(P: np.ndarray, parts) -> np.ndarray:
        return chamfer.log_likelihood(P, cam, cf)

    got = limbs3d.reseat_limbs(start, library, log_lik, sweeps=1)
    np.testing.assert_allclose(got, Y)
