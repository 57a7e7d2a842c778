"""The 2D loose-limbed model: relative states, conditionals, views, depth order."""
import numpy as np
import pytest

from stages import limbs2d
from stages.body.camera import orbit_camera
from stages.lift3d import ViewSampling
from stages.mocap import clip_path, read_clip
from stages.render import view_indices as render_views


@pytest.fixture(scope="module")
def walk():
    return read_clip(clip_path("humanoid3d_walk"), name="w").Y


@pytest.fixture(scope="module")
def model(walk):
    return limbs2d.fit_limb_model(walk, limbs2d.LimbTraining(
        views=ViewSampling(views_per_pose=24), components=2))


def test_relative_state_inverts():
    rng = np.random.default_rng(0)
    Xa = np.c_[rng.uniform(0, 600, (50, 2)), rng.uniform(-3, 3, 50), rng.uniform(50, 200, 50),
               rng.uniform(0, 1, 50)]
    Xb = np.c_[rng.uniform(0, 600, (50, 2)), rng.uniform(-3, 3, 50), rng.uniform(50, 200, 50),
               rng.uniform(0, 1, 50)]
    r = limbs2d.relative_state(Xa, Xb)
    back = limbs2d.compose_state(Xa, r)
    np.testing.assert_allclose(back[:, [0, 1, 3, 4]], Xb[:, [0, 1, 3, 4]], atol=1e-9)
    np.testing.assert_allclose(limbs2d.wrap_angle(back[:, 2] - Xb[:, 2]), 0, atol=1e-12)
    # hand-worked: b one scale-unit along a's axis, rotated by +90 deg
    a = np.array([[100.0, 100.0, np.pi / 2, 50.0, 1.0]])
    b = np.array([[100.0, 150.0, np.pi, 100.0, 0.5]])
    np.testing.assert_allclose(limbs2d.relative_state(a, b),
                               [[1.0, 0.0, np.pi / 2, np.log(2), 0.5]], atol=1e-12)


def test_conditional_matches_its_mixture_and_jacobian(model):
    from sklearn.mixture import GaussianMixture
    c = model.conditional(2, 0, 1)
    g = GaussianMixture(len(c.weights), covariance_type="full")
    g.weights_, g.means_, g.covariances_ = c.weights, c.means, c.covariances
    g.precisions_cholesky_ = np.linalg.cholesky(np.linalg.inv(c.covariances))
    rng = np.random.default_rng(1)
    xa = np.array([[320.0, 240.0, -1.4, 120.0, 0.9]] * 3)
    xb = c.sample(xa, rng)
    r = limbs2d.relative_state(xa[:1], xb)
    expect = g.score_samples(r) + limbs2d.log_jacobian(xa[:1], xb)
    np.testing.assert_allclose(c.log_density(xa[:1], xb)[0], expect, rtol=1e-4, atol=1e-4)


def test_view_indices_agree_with_render(walk):
    cam = orbit_camera(walk[:, :3].mean(0), 130, 10, 5)
    np.testing.assert_array_equal(
        limbs2d.view_indices(walk, np.tile(cam.centre, (len(walk), 1))),
        render_views(walk, cam))


def test_depth_order_and_occlusion_in_side_views(model):
    names = ("torso", "head", "left_upper_arm", "left_lower_arm", "right_upper_arm",
             "right_lower_arm", "left_thigh", "left_shin", "right_thigh", "right_shin")
    i = {n: k for k, n in enumerate(names)}
    # view 2: the camera sees the right side: the right arm is in front of the torso,
    # which is in front of the left arm; view 6 the other way round
    r2, r6 = model.depth_rank[2], model.depth_rank[6]
    assert r2[i["right_upper_arm"]] < r2[i["torso"]] < r2[i["left_upper_arm"]]
    assert r6[i["left_upper_arm"]] < r6[i["torso"]] < r6[i["right_upper_arm"]]
    assert model.can_occlude[2, i["torso"], i["left_upper_arm"]]
    assert not model.can_occlude[2, i["left_upper_arm"], i["torso"]]
    np.testing.assert_allclose(model.view_prior.sum(), 1)


def test_mirror_view_is_the_view_of_the_body_mirrored_in_depth(walk):
    # every pose with its root on z = 0 and its camera 5 m down +z: mirror_pose reflects
    # it through the plane perpendicular to the line of sight (same image, left and
    # right exchanged); its view must be mirror_view of the pose's view
    from scipy.spatial.transform import Rotation
    from stages.body import quaternion as quat
    from stages.body.skeleton import mirror_pose
    Y = np.repeat(walk[::10], 8, axis=0)
    Y[:, 2] = 0.0
    # turned about +Y by 0, 45, ..., 315 degrees (+ 10 off the bins' edges)
    yaw = Rotation.from_euler("y", np.tile(np.arange(8) * 45.0 + 10.0, len(walk[::10]))[:, None],
                              degrees=True)
    Y[:, 3:7] = quat.from_rotation(yaw * quat.to_rotation(Y[:, 3:7]))
    cams = Y[:, :3] + [0.0, 1.0, 5.0]
    v = limbs2d.view_indices(Y, cams)
    assert len(np.unique(v)) == 8
    np.testing.assert_array_equal(limbs2d.view_indices(mirror_pose(Y), cams),
                                  limbs2d.mirror_view(v))
    assert [limbs2d.mirror_view(k) for k in range(8)] == [4, 3, 2, 1, 0, 7, 6, 5]


def test_conditional_wraps_the_angle_difference_per_component():
    """Components with mean angles near +pi and -pi: each one's angle difference is
    wrapped on its own (against a naive float64 loop with scipy's normal)."""
    from scipy.stats import multivariate_normal
    rng = np.random.default_rng(3)
    means = np.array([[0.1, 1.0, 3.0, 0.0, 0.8], [0.0, 0.9, -3.05, 0.1, 0.7],
                      [0.2, 1.1, 0.0, -0.1, 0.9]])
    A = rng.normal(size=(3, 5, 5)) * 0.1
    covs = A @ np.swapaxes(A, 1, 2) + np.eye(5) * 0.01
    w = np.array([0.5, 0.3, 0.2])
    c = limbs2d.LimbConditional(w, means, covs)
    xa = np.array([[300.0, 200.0, 0.4, 100.0, 0.9], [310.0, 190.0, -2.9, 110.0, 1.0]])
    xb = np.column_stack([rng.uniform(250, 350, 7), rng.uniform(150, 300, 7),
                          rng.uniform(-np.pi, np.pi, 7), rng.uniform(90, 120, 7),
                          rng.uniform(0.5, 1.1, 7)])
    xb[:3, 2] = xa[0, 2] + np.array([3.1, -3.1, np.pi - 1e-3])   # differences near ±pi
    want = np.zeros((2, 7))
    for i, a in enumerate(xa):
        r = limbs2d.relative_state(a[None], xb)
        comp = []
        for k in range(3):
            d = r - means[k]
            d[:, 2] = (d[:, 2] + np.pi) % (2 * np.pi) - np.pi
            comp.append(np.log(w[k]) + multivariate_normal(np.zeros(5), covs[k]).logpdf(d))
        want[i] = np.logaddexp.reduce(comp, axis=0) + limbs2d.log_jacobian(a[None], xb)
    np.testing.assert_allclose(c.log_density(xa, xb), want, rtol=1e-4, atol=2e-3)
