"""The likelihood of poses that differ in a few parts (stages.part_likelihood) against
the whole body's (stages.chamfer)."""
import numpy as np

from stages import chamfer, limbs3d, mocap, part_likelihood


def _limb_candidates(Y, limb, n, rng):
    """Y and n poses with ``limb`` in configurations of the dance clip's (which swing
    the arms in front of the torso and the legs across each other)."""
    dance = mocap.read_clip(mocap.clip_path("humanoid3d_dance_a")).Y
    cols = limbs3d.limb_columns(limb)
    cand = np.repeat(Y[None], n + 1, axis=0)
    cand[1:, cols] = dance[rng.choice(len(dance), n, replace=False)][:, cols]
    return cand


def test_changed_parts_costs_equal_the_whole_bodys(rendered):
    # every limb moved through configurations that hide and uncover the unchanged
    # parts' outline: the three terms as the whole body's, term by term
    Y, cam, cf = rendered
    rng = np.random.default_rng(0)
    cfg = chamfer.ChamferConfig()
    hidden_changes = 0
    for limb, parts in limbs3d.LIMB_PARTS.items():
        cand = _limb_candidates(Y, limb, 40, rng)
        want = chamfer.chamfer_costs(cand, cam, cf, cfg)
        got = part_likelihood.changed_parts_costs(cand, parts, cam, cf, cfg)
        for term in ("silhouette", "coverage", "edge"):
            np.testing.assert_allclose(got[term], want[term], rtol=0, atol=1e-9)
        np.testing.assert_allclose(
            part_likelihood.changed_parts_log_likelihood(cand, parts, cam, cf, cfg),
            chamfer.log_likelihood(cand, cam, cf, cfg), rtol=0, atol=1e-8)
        # the test must exercise the occlusion of unchanged parts by the moved limb
        vis = chamfer.point_distances(cand, cam, cf, cfg, dtype=np.float32).visible
        hidden_changes += int(np.any(vis[1:] != vis[:1]))
    assert hidden_changes >= 2


def test_poses_at_the_camera_read_the_truncation(rendered):
    # the body at the camera centre (parts that do not project: NaN ends), its left arm
    # in other configurations: all three terms at the truncation, as for the whole body
    Y, cam, cf = rendered
    Y = Y.copy()
    Y[:3] = cam.centre
    cand = _limb_candidates(Y, "left_arm", 3, np.random.default_rng(1))
    cfg = chamfer.ChamferConfig()
    with np.errstate(invalid="ignore", divide="ignore"):      # the projections' NaNs
        got = part_likelihood.changed_parts_costs(cand, (2, 3), cam, cf, cfg)
        want = chamfer.chamfer_costs(cand, cam, cf, cfg)
    for term in ("silhouette", "coverage", "edge"):
        np.testing.assert_allclose(got[term], want[term])
