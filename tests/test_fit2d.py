"""The 2D refinement: exact on synthetic data, and it never worsens the fit."""
import numpy as np

from stages import fit2d
from stages.body import skeleton as sk
from stages.body.camera import orbit_camera
from stages.body.state2d import endpoints_from_states, states_from_pose
from stages.mocap import clip_path, read_clip


def test_zero_delta_is_identity():
    Y = read_clip(clip_path("humanoid3d_walk"), name="w").Y[:5]
    np.testing.assert_allclose(fit2d.apply_delta(Y, np.zeros((5, fit2d.N_DOF))), Y,
                               atol=1e-12)


def test_refinement_recovers_pose_from_a_perturbed_start():
    Y = read_clip(clip_path("walker/turn_left0"), name="w").Y[::4]
    cam = orbit_camera(Y[:, :3].mean(0), 60, 10, 5)
    ends = endpoints_from_states(states_from_pose(Y, cam))
    rng = np.random.default_rng(0)
    delta = rng.normal(0, 0.08, (len(Y), fit2d.N_DOF))
    delta[:, :3] = rng.normal(0, 0.05, (len(Y), 3))
    Y0 = fit2d.apply_delta(Y, delta)
    err = lambda A: np.linalg.norm(sk.forward_kinematics(A).markers
                                   - sk.forward_kinematics(Y).markers, axis=-1).mean()
    # a weak prior: the 2D evidence must dominate
    Y1 = fit2d.refine_to_2d(Y0, ends, cam, sigma_px=1.0,
                            sigma_prior=fit2d.prior_sigmas(10.0, 10.0), n_iter=30)
    assert err(Y0) > 0.03
    assert err(Y1) < 0.25 * err(Y0), (err(Y0), err(Y1))
    # the head centre is no part endpoint: it is not observed (NaN)
    reproj = np.nanmean(np.abs(cam.project(sk.forward_kinematics(Y1).points)
                               - fit2d.observed_points(ends)))
    assert reproj < 0.5


def test_observed_points_average_shared_joints():
    ends = np.zeros((1, 10, 2, 2))
    ends[0, 0, 1] = [1, 1]     # torso distal = thorax
    ends[0, 1, 0] = [3, 3]     # head proximal = thorax
    ends[0, 2] = np.nan        # an unknown part
    pts = fit2d.observed_points(ends)
    np.testing.assert_allclose(pts[0, sk.MARKER_INDEX["thorax"]], [2, 2])
    assert np.isnan(pts[0, sk.MARKER_INDEX["left_shoulder"]]).all()
