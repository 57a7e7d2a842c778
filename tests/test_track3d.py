"""3D tracking: forward-backward NBP against the Kalman smoother, the Chamfer likelihood
on a rendered frame, the temporal model."""
from functools import partial

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from conftest import rendered_features
from stages import chamfer, mocap, nbp, track3d
from stages.body import quaternion as quat
from stages.body.skeleton import theta_slice


# ------------------------------------------------------------ Kalman smoother
def rts_smoother(y: np.ndarray, q: float, r: float, p0: float = 1e6):
    """The Rauch-Tung-Striebel smoother of x_t = x_t-1 + N(0, q), y_t = x_t + N(0, r)
    (independent per dimension), with a diffuse prior on x_0."""
    T = len(y)
    m_f, P_f = np.zeros_like(y), np.zeros_like(y)
    m_p, P_p = np.zeros_like(y), np.zeros_like(y)
    m, P = np.zeros(y.shape[1]), np.full(y.shape[1], p0)
    for t in range(T):
        if t:
            m, P = m_f[t - 1], P_f[t - 1] + q
        m_p[t], P_p[t] = m, P
        K = P / (P + r)
        m_f[t], P_f[t] = m + K * (y[t] - m), (1 - K) * P
    m_s, P_s = m_f.copy(), P_f.copy()
    for t in range(T - 2, -1, -1):
        G = P_f[t] / P_p[t + 1]
        m_s[t] = m_f[t] + G * (m_s[t + 1] - m_p[t + 1])
        P_s[t] = P_f[t] + G * G * (P_s[t + 1] - P_p[t + 1])
    return m_s, P_s


def test_rts_reference_equals_the_joint_gaussian():
    y = np.random.default_rng(1).normal(0, 1, (6, 1))
    q, r = 0.3, 0.5
    m, P = rts_smoother(y, q, r)
    T = len(y)
    L = np.diag(np.full(T, 1 / r))              # information form of the whole chain
    for t in range(T - 1):
        L[t, t] += 1 / q
        L[t + 1, t + 1] += 1 / q
        L[t, t + 1] = L[t + 1, t] = -1 / q
    C = np.linalg.inv(L)
    np.testing.assert_allclose(m[:, 0], C @ (y[:, 0] / r), atol=1e-5)
    np.testing.assert_allclose(P[:, 0], np.diag(C), atol=1e-5)


def test_forward_backward_nbp_matches_the_kalman_smoother():
    rng = np.random.default_rng(0)
    T, D, q, r = 10, 2, 0.2, 0.5
    x = np.cumsum(rng.normal(0, np.sqrt(q), (T, D)), axis=0)
    y = x + rng.normal(0, np.sqrt(r), (T, D))
    m_s, P_s = rts_smoother(y, q, r)
    temporal = track3d.TemporalGaussian(np.full(D, np.sqrt(q)))
    means, variances = [], []
    for seed in range(4):
        g = np.random.default_rng(seed)
        # proposals: a broad kernel density around each observation
        props = [nbp.Proposal(y[t] + g.normal(0, 1.0, (200, D)), np.zeros(200),
                              np.full(D, 0.3)) for t in range(T)]
        loglik = lambda t, X: -0.5 * np.sum((X - y[t]) ** 2, axis=1) / r
        res = track3d.smooth_chain(props, loglik, temporal, 600, g)
        mu = np.stack([b.weights @ b.x for b in res.beliefs])
        var = np.stack([b.weights @ (b.x - mu[t]) ** 2 for t, b in enumerate(res.beliefs)])
        means.append(mu)
        variances.append(var)
    mu, var = np.mean(means, 0), np.mean(variances, 0)
    sd = np.sqrt(P_s)
    assert np.max(np.abs(mu - m_s) / sd) < 0.25, np.abs(mu - m_s) / sd
    ratio = var / P_s
    assert 0.7 < ratio.mean() < 1.3 and ratio.min() > 0.4, ratio
    # smoothing, not filtering: the first frame knows the later observations
    filtered_0 = y[0]
    assert np.abs(mu[0] - m_s[0]).max() < np.abs(filtered_0 - m_s[0]).max()


# ------------------------------------------------------------ dynamics
def test_temporal_rates_of_a_known_motion():
    Y = np.zeros((5, 47))
    Y[:, 3::4] = 1.0
    Y[:, 0] = 0.1 * np.arange(5)                   # 0.1 m per frame along x
    angles = 0.02 * np.arange(5)                   # the right knee turning
    Y[:, theta_slice("right_knee")] = quat.about_z(angles)
    rates = track3d.temporal_rates([Y], [30.0])
    assert rates[0] == pytest.approx(3.0)          # m/s
    assert rates[1] == pytest.approx(0.0)
    # a quaternion about z: (cos a/2, 0, 0, sin a/2); d/dt ~ 0.01 * 30 per component
    sl = theta_slice("right_knee")
    assert rates[sl][3] == pytest.approx(30 * np.sin(0.01), rel=1e-3)
    std = track3d.temporal_std(rates, 60.0, track3d.TrackConfig(temporal_scale=1.0))
    assert std[0] == pytest.approx(0.05)           # half the step at twice the frame rate


def test_continuous_reference_removes_sign_flips():
    clip = mocap.read_clip(mocap.clip_path("walker/turn_left1"))
    Y = clip.Y.copy()
    Y[::2, 3:7] *= -1                               # the same rotations, flipped signs
    ref = track3d.continuous_reference(Y)
    assert np.all(np.sum(ref[1:, 3:7] * ref[:-1, 3:7], axis=1) > 0)
    aligned = track3d.align_to(Y[:, None], ref)[:, 0]
    np.testing.assert_allclose(aligned, ref)


# ------------------------------------------------------------ Chamfer likelihood
def perturbed(Y: np.ndarray, rng: np.random.Generator) -> list:
    """The true pose moved, with single joints turned, and turned about the vertical."""
    out = []
    for d in ([0.08, 0, 0], [0, 0.06, 0], [0, 0, 0.4]):
        p = Y.copy()
        p[:3] += d                                 # moved aside, up, back
        out.append(p)
    for joint in ("left_hip", "right_shoulder", "chest", "right_knee", "left_elbow"):
        p = Y.copy()
        sl = theta_slice(joint)
        if joint.endswith(("knee", "elbow")):
            turn = quat.about_z(np.array(0.5))
        else:
            axis = rng.normal(0, 1, 3)
            turn = quat.from_rotation(Rotation.from_rotvec(0.5 * axis / np.linalg.norm(axis)))
        p[sl] = quat.multiply(Y[sl], turn)
        out.append(p)
    p = Y.copy()
    yaw = quat.from_rotation(Rotation.from_rotvec([0.0, 0.6, 0.0]))   # 34 degrees
    p[3:7] = quat.multiply(yaw, Y[3:7])
    out.append(p)
    return out


def test_chamfer_likelihood_is_highest_at_the_true_pose(rendered):
    Y, cam, cf = rendered
    others = perturbed(Y, np.random.default_rng(0))
    ll = chamfer.log_likelihood(np.stack([Y] + others), cam, cf)
    assert np.all(ll[0] > ll[1:]), ll
    costs = chamfer.chamfer_costs(Y[None], cam, cf)
    # the true pose of a rendered frame fits its silhouette to about a pixel
    assert costs["silhouette"][0] < 2.0 and costs["coverage"][0] < 3.0, costs


def test_occluded_outline_points_are_left_out():
    # a far torso (vertical) and a near thin bar across it
    ends = np.array([[[[100.0, 50.0], [100.0, 150.0]],
                      [[60.0, 100.0], [140.0, 100.0]]]])
    radii = np.array([[[20.0, 20.0], [5.0, 5.0]]])
    pts = chamfer.part_points(ends, radii, 20, np.array([-1.0, 1.0])).reshape(1, -1, 2)
    vis = chamfer.outline_visibility(pts, ends, radii, np.array([[5.0, 4.0]]))[0]
    torso, bar = pts[0, :40], pts[0, 40:]
    behind_bar = np.abs(torso[:, 1] - 100) < 4.5
    assert behind_bar.any()
    np.testing.assert_array_equal(vis[:40], ~behind_bar)
    assert vis[40:].all()                          # the near bar is seen whole
    # the same layout with the bar behind: now the bar's middle is hidden
    vis = chamfer.outline_visibility(pts, ends, radii, np.array([[4.0, 5.0]]))[0]
    assert vis[:40].all()
    np.testing.assert_array_equal(vis[40:], ~((bar[:, 0] > 80.5) & (bar[:, 0] < 119.5)))


def all_pairs_occluded(points, owner_depth, ends, radii, depth, own=None,
                       margin_m=chamfer.OCCLUSION_MARGIN_M):
    """The naive reference of chamfer.occluded: every point against every occluder."""
    inside = chamfer.segment_distance(points, ends, radii) < -0.5          # (N, Q, p)
    nearer = depth[:, None, :] < owner_depth[..., None] - margin_m         # (N, Q, p)
    if own is not None:
        nearer[:, np.arange(len(own)), own] = False
    return np.any(inside & nearer, axis=-1)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_occlusion_by_runs_equals_every_point_against_every_part(dtype):
    # the pruned pairs (bounding boxes, depth order) against all points x all parts:
    # random bodies of 15 trapezoids, some with a NaN part, some points on a box's edge
    rng = np.random.default_rng(3)
    N, P, K = 40, 15, 12
    ends = rng.uniform(0, 200, (N, P, 2, 2))
    radii = rng.uniform(1, 25, (N, P, 2))
    depth = rng.uniform(3, 6, (N, P))
    ends[3, 4] = np.nan
    pts = chamfer.part_points(ends, radii, K // 2, np.array([-1.0, 1.0])).reshape(N, -1, 2)
    pts[5, 7] = ends[5, 2, 0] + [radii[5, 2].max(), 0.0]
    pts, ends, radii = (a.astype(dtype) for a in (pts, ends, radii))
    owner = np.repeat(np.arange(P), K)
    full = all_pairs_occluded(pts, depth[:, owner], ends, radii, depth, owner)
    runs = chamfer.occluded(pts, depth[:, owner], ends, radii, depth, owner, group=K)
    assert 0.05 < full.mean() < 0.6              # a real mix of hidden and seen points
    np.testing.assert_array_equal(runs, full)
    # one pose's runs against many poses' occluders (broadcast), no own part
    sub = np.arange(5) + 2
    full = all_pairs_occluded(pts[:1, :12 * 5], depth[:1, owner[:60]], ends[:, sub],
                              radii[:, sub], depth[:, sub])
    runs = chamfer.occluded(pts[:1, :12 * 5], depth[:1, owner[:60]], ends[:, sub],
                            radii[:, sub], depth[:, sub], group=K)
    np.testing.assert_array_equal(runs, full)
    # a run with a NaN point: the others are still measured (a bar of radius 20 at depth
    # 3 hides the three points on its axis, 0.6 px inside its side too)
    bar_ends, bar_radii = np.array([[[[0.0, 0.0], [100.0, 0.0]]]]), np.full((1, 1, 2), 20.0)
    run = np.array([[[50.0, 0.0], [60.0, 19.4], [70.0, 0.0], [np.nan, 0.0]]])
    for occluded in (all_pairs_occluded, partial(chamfer.occluded, group=4)):
        hidden = occluded(run, np.full((1, 4), 5.0), bar_ends, bar_radii, np.array([[3.0]]))
        np.testing.assert_array_equal(hidden, [[True, True, True, False]])


def test_temporal_mixture_density_and_samples():
    std = np.array([0.1, 0.2])
    k = track3d.TemporalGaussian(std, outlier_weight=0.25, outlier_scale=10.0)
    x0, x1 = np.array([[0.0, 0.0]]), np.array([[0.05, -0.1], [2.0, 1.0]])
    # hand-worked: 0.75 N(x; 0, std^2) + 0.25 N(x; 0, (10 std)^2), per dimension product
    def normal(x, s):
        return np.prod(np.exp(-0.5 * (x / s) ** 2) / (np.sqrt(2 * np.pi) * s), axis=-1)
    want = np.log(0.75 * normal(x1, std) + 0.25 * normal(x1, 10 * std))
    np.testing.assert_allclose(k.log_density(x0, x1)[0], want, rtol=1e-10)
    draws = k.sample(np.zeros((40000, 2)), np.random.default_rng(0))
    # the mixture's variance: 0.75 s^2 + 0.25 (10 s)^2
    np.testing.assert_allclose(draws.var(0), (0.75 + 25.0) * std ** 2, rtol=0.05)


def test_stance_prior_of_a_lifted_and_a_shifted_pose():
    clip = mocap.read_clip(mocap.clip_path("walker/turn_left1"))
    Y = clip.Y[:1].copy()
    from stages.body.skeleton import MARKER_INDEX, forward_kinematics
    pts = forward_kinematics(Y).points[0]
    low = min(pts[MARKER_INDEX["left_ankle"], 1], pts[MARKER_INDEX["right_ankle"], 1])
    offset = (pts[0] - 0.5 * (pts[MARKER_INDEX["left_ankle"]]
                              + pts[MARKER_INDEX["right_ankle"]]))[[0, 2]]
    up = Y.copy()
    up[0, 1] += 0.1                                 # 10 cm higher: the balance is kept
    stance = track3d.Stance(height=low, ground_sigma=0.05, balance=0.2)
    lp = track3d.stance_log_prior(np.concatenate([Y, up]), stance)
    balance = -0.5 * np.sum((offset / 0.2) ** 2)
    np.testing.assert_allclose(lp, [balance, balance - 0.5 * (0.1 / 0.05) ** 2], atol=1e-9)
    # the ground term alone; the balance term alone
    only_ground = track3d.Stance(height=low, ground_sigma=0.05, balance=0.0)
    np.testing.assert_allclose(track3d.stance_residuals(up, only_ground), [[0.1 / 0.05]],
                               atol=1e-9)
    only_balance = track3d.Stance(height=low, ground_sigma=0.0, balance=0.2)
    np.testing.assert_allclose(track3d.stance_residuals(up, only_balance), [offset / 0.2],
                               atol=1e-9)



def test_the_ground_residual_off_the_ground_is_the_mixtures_log_density():
    # -r^2 / 2 against the mixture's log density written out with scipy.stats: equal up
    # to one constant over heights from below the floor to 1.5 m above it, a density
    # that integrates to 1, and air_weight 0 is the plain Gaussian's residual
    from scipy.stats import norm
    h0, sg, w, sa = 0.065, 0.02, 0.15, 0.37
    stance = track3d.Stance(height=h0, ground_sigma=sg, balance=0.0, air_weight=w,
                            air_sigma=sa)
    h = np.linspace(-0.2, 1.5, 3401)
    s = np.hypot(sa, sg)
    p = ((1 - w) * norm.pdf(h, h0, sg)
         + w * 2 / s * norm.pdf((h - h0) / s) * norm.cdf(sa / sg * (h - h0) / s))
    r = track3d.ground_residual(h, stance)
    gap = -0.5 * r ** 2 - np.log(p)
    assert np.all(np.isfinite(r)) and np.ptp(gap) < 1e-9
    assert abs(np.trapezoid(p, h) - 1) < 1e-3
    # the feet 1 m up cost a few nats, not the ground term's 1250
    assert 0.5 * r[np.searchsorted(h, h0 + 1.0)] ** 2 < 10
    on_ground = track3d.Stance(height=h0, ground_sigma=sg, balance=0.0)
    np.testing.assert_allclose(track3d.ground_residual(h, on_ground), (h - h0) / sg)



def test_a_jumps_apex_stays_in_the_air_with_the_air_term():
    # the jump clip's highest frame, the lower ankle 0.29 m above its standing height,
    # fitted to its render from the true pose: the ground term alone pulls the feet down
    # by sliding the body ~0.3 m away along the viewing ray; the air term keeps it
    from conftest import rendered_features
    from stages import fit2d
    from stages.body.skeleton import forward_kinematics, lowest_ankle
    clip = mocap.read_clip(mocap.clip_path("humanoid3d_jump"))
    heights = lowest_ankle(forward_kinematics(clip.Y).points)
    h0, t = float(np.median(heights)), int(np.argmax(heights))
    assert heights[t] - h0 > 0.25
    clip, cam, (cf,) = rendered_features("humanoid3d_jump", slice(t - 6, t + 6), [6],
                                         seeds=[0])
    Y = clip.Y[t]
    ray = (Y[:3] - cam.centre) / np.linalg.norm(Y[:3] - cam.centre)

    def fitted(stance):
        prior = lambda A, points=None: track3d.stance_residuals(A, stance, points)
        Y1 = fit2d.refine_to_image(Y[None], cam, cf, chamfer.ChamferConfig(), 1.0, 10,
                                   fit2d.prior_sigmas(1.0), prior_residuals=prior)[0]
        err = np.linalg.norm(forward_kinematics(Y1[None]).markers
                             - forward_kinematics(Y[None]).markers, axis=-1).mean()
        return (Y1[:3] - Y[:3]) @ ray, err

    shift, err = fitted(track3d.Stance(h0, 0.02, 0.0))
    assert shift > 0.15 and err > 0.15, (shift, err)
    shift, err = fitted(track3d.Stance(h0, 0.02, 0.0, air_weight=0.02, air_sigma=0.37))
    assert abs(shift) < 0.06 and err < 0.06, (shift, err)

@pytest.mark.parametrize("line, message", [
    ("ground_air_weight = 1.0", "'track.ground_air_weight' must be in [0, 1)"),
    ("ground_air_sigma_m = 0.0", "'track.ground_air_sigma_m' must be > 0"),
])
def test_the_air_terms_settings_are_checked(tmp_path, line, message):
    from monopose_cli.config import load_config
    from monopose_cli.errors import ConfigError
    (tmp_path / "c.toml").write_text(f'action = "dancing"\n[track]\n{line}\n')
    with pytest.raises(ConfigError) as caught:
        load_config(None, tmp_path / "c.toml")
    assert message in str(caught.value)

def test_chamfer_jacobian_by_the_parts_equals_forward_differences(rendered):
    # the chain rule through the projected parts against plain forward differences of
    # the residuals in every tangent direction, at the true pose and perturbed ones
    Y, cam, cf = rendered
    from stages import fit2d
    rng = np.random.default_rng(5)
    poses = np.stack([Y] + perturbed(Y, rng)[:5])
    eps = 1e-5
    steps = eps * np.eye(fit2d.N_DOF)
    Y_steps = fit2d.apply_delta(np.repeat(poses, fit2d.N_DOF, axis=0),
                                np.tile(steps, (len(poses), 1)))
    r0 = chamfer.chamfer_residuals(poses, cam, cf)
    rs = chamfer.chamfer_residuals(Y_steps, cam, cf).reshape(len(poses), fit2d.N_DOF, -1)
    J_fd = (rs - r0[:, None]) / eps
    J = chamfer.chamfer_jacobian(poses, Y_steps.reshape(len(poses), fit2d.N_DOF, -1), eps,
                                 cam, cf)
    assert J.shape == J_fd.shape
    assert np.abs(J_fd).max() > 1.0                 # the residuals do move
    # equal but for residuals at a kink of the bilinear map or of a truncation
    close = np.isclose(J, J_fd, rtol=1e-2, atol=1e-2)
    assert close.mean() > 0.995, close.mean()
    err = np.linalg.norm(J - J_fd, axis=2) / np.maximum(np.linalg.norm(J_fd, axis=2), 1e-9)
    assert np.median(err) < 1e-3 and err.max() < 0.1, (np.median(err), err.max())


def test_the_image_fit_reuses_distances_as_a_fresh_fit_computes_them(rendered):
    # refine_to_image keeps the distances of the poses it scored and takes the Jacobian
    # at the accepted ones from them: the fit must be the plain Levenberg-Marquardt that
    # computes the residuals' distances afresh for every Jacobian, pose for pose
    Y, cam, cf = rendered
    from stages import fit2d
    rng = np.random.default_rng(11)
    Y0 = np.stack([Y] + perturbed(Y, rng)[:5])
    sigmas = fit2d.prior_sigmas(0.3)

    def residuals(P, rows):
        return chamfer.chamfer_residuals(P, cam, cf)

    def jacobian(P, P_steps, eps, rows):
        return chamfer.chamfer_jacobian(P, P_steps, eps, cam, cf)

    fresh = fit2d.refine(Y0, residuals, sigmas, 6, jacobian=jacobian)
    kept = fit2d.refine_to_image(Y0, cam, cf, chamfer.ChamferConfig(), 1.0, 6, sigmas)
    assert np.abs(fresh - Y0).max() > 1e-3                              # the fits move
    np.testing.assert_allclose(kept, fresh, rtol=0, atol=1e-9)


def test_point_distances_where_takes_rows_from_each_batch(rendered):
    Y, cam, cf = rendered
    rng = np.random.default_rng(2)
    A, B = np.stack(perturbed(Y, rng)[:3]), np.stack(perturbed(Y, rng)[:3])
    dA, dB = (chamfer.residual_distances(P, cam, cf) for P in (A, B))
    mask = np.array([True, False, True])
    both = dA.where(mask, dB)
    direct = chamfer.residual_distances(np.where(mask[:, None], A, B), cam, cf)
    for name in ("silhouette", "edge", "visible", "coverage", "coverage_part", "bad",
                 "points"):
        np.testing.assert_array_equal(getattr(both, name), getattr(direct, name), name)


def test_a_depth_shifted_pose_comes_back_by_the_image_or_the_stance(rendered):
    # the true pose slid 0.3 m along its viewing ray projects almost where it was; a
    # tight prior on the root (0.3 m) holds it there against the image, the feet on the
    # ground pull it back; with a free root the image alone brings it back
    Y, cam, cf = rendered
    from stages import fit2d
    from stages.body.skeleton import forward_kinematics, lowest_ankle
    ray = (Y[:3] - cam.centre) / np.linalg.norm(Y[:3] - cam.centre)
    Y0 = Y.copy()
    Y0[:3] += 0.3 * ray
    stance = track3d.Stance(float(lowest_ankle(forward_kinematics(Y[None]).points)[0]),
                            ground_sigma=0.02, balance=0.0)

    def depth_error(root_sigma, prior=None):
        Y1 = fit2d.refine_to_image(Y0[None], cam, cf, chamfer.ChamferConfig(), 1.0, 10,
                                   fit2d.prior_sigmas(root_sigma), prior_residuals=prior)[0]
        return abs((Y1[:3] - Y[:3]) @ ray)

    held = depth_error(0.3)
    grounded = depth_error(0.3, lambda A, points=None: track3d.stance_residuals(
        A, stance, points))
    free = depth_error(3.0)
    assert held > 0.15 and grounded < 0.7 * held, (held, grounded)
    assert free < 0.03, free


def test_combining_runs_is_the_best_path_by_brute_force():
    import itertools
    from stages.body.skeleton import forward_kinematics
    clip = mocap.read_clip(mocap.clip_path("walker/turn_left1"))
    rng = np.random.default_rng(3)
    T, K, sigma = 5, 3, 0.05
    poses = np.repeat(clip.Y[:T, None], K, axis=1).copy()
    poses[..., :3] += rng.normal(0, 0.05, (T, K, 3))        # the runs disagree a little
    ll = rng.normal(0, 10.0, (T, K))                      # comparable with the jumps
    M = forward_kinematics(poses.reshape(T * K, -1)).markers.reshape(T, K, -1)

    def objective(path):
        jumps = sum(np.sum((M[t - 1, path[t - 1]] - M[t, path[t]]) ** 2)
                    for t in range(1, T))
        return sum(ll[t, path[t]] for t in range(T)) - jumps / (2 * sigma ** 2)

    best = max(itertools.product(range(K), repeat=T), key=objective)
    path = track3d.combine_runs(poses, ll, sigma)
    assert tuple(path) == best
    picked = track3d.pick_path([track3d.TrackResult(poses[:, k], poses[:, k, None],
                                                    np.ones((T, 1)), ll[:, k])
                                for k in range(K)], path)
    np.testing.assert_array_equal(picked.pose, poses[np.arange(T), path])
    np.testing.assert_array_equal(picked.log_likelihood, ll[np.arange(T), path])


# ------------------------------------------------------------ heading and mirrors
def _walk_in_view(clip_name: str = "walker/turn_left0"):
    """A train clip's poses and a camera 5 m off, looking across the walk at 45 deg."""
    from stages.body.camera import look_at
    Y = mocap.read_clip(mocap.clip_path(clip_name)).Y
    mid = Y[len(Y) // 2, :3]
    heading = track3d.facing(Y[len(Y) // 2])
    side = np.array([-heading[1], heading[0]])
    d = (heading + side) / np.sqrt(2) * 5.0                 # ahead and to one side
    eye = np.array([mid[0] + d[0], 1.7, mid[2] + d[1]])
    return Y, look_at(eye, mid)


def test_depth_mirror_reflects_the_markers_across_the_ray_plane():
    from stages.body.skeleton import MARKER_MIRROR, forward_kinematics
    Y, cam = _walk_in_view()
    Y = Y[::7]
    Ym = track3d.depth_mirror(Y, cam.centre)
    M, Mm = forward_kinematics(Y).markers, forward_kinematics(Ym).markers
    n = Y[:, :3] - cam.centre
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    reflected = M - 2 * np.sum((M - Y[:, None, :3]) * n[:, None], -1, keepdims=True) * n[:, None]
    np.testing.assert_allclose(Mm, reflected[:, list(MARKER_MIRROR)], atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(quat.normalise(Ym[:, 3:7]), axis=1), 1.0)
    # its own inverse, and the image nearly the same (labels exchanged)
    back = forward_kinematics(track3d.depth_mirror(Ym, cam.centre)).markers
    np.testing.assert_allclose(back, M, atol=1e-9)
    px = np.linalg.norm(cam.project(Mm) - cam.project(M)[:, list(MARKER_MIRROR)], axis=-1)
    # perspective only: a point x off the ray and d off the plane moves ~ f x 2d / Z^2
    assert px.max() < 600 * 0.5 * 2 * 0.5 / 5.0 ** 2 and px.mean() < 3.0
    # it faces the other way along the ray
    ray = n[:, [0, 2]] / np.linalg.norm(n[:, [0, 2]], axis=1, keepdims=True)
    f, fm = track3d.facing(Y), track3d.facing(Ym)
    assert np.all(np.sign(np.sum(f * ray, 1)) == -np.sign(np.sum(fm * ray, 1)))


def test_limb_exchange_swaps_the_limbs_in_the_body_frame():
    # the root stays; in the body's own frame (pelvis at the origin, root rotation
    # undone) each marker of the exchanged pose is its mirror marker reflected across
    # the body's sagittal plane (local z -> -z); and the exchange is its own inverse
    from stages.body.skeleton import MARKER_MIRROR, forward_kinematics
    Y, cam = _walk_in_view()
    Y = Y[::7]
    Yx = track3d.limb_exchange(Y)
    np.testing.assert_array_equal(Yx[:, :7], Y[:, :7])
    def local(P):
        R = quat.to_matrix(Y[:, 3:7])                                 # (N, 3, 3)
        return np.einsum("nji,nmj->nmi", R, P - Y[:, None, :3])
    M, Mx = local(forward_kinematics(Y).markers), local(forward_kinematics(Yx).markers)
    np.testing.assert_allclose(Mx, M[:, list(MARKER_MIRROR)] * [1, 1, -1], atol=1e-9)
    back = forward_kinematics(track3d.limb_exchange(Yx)).markers
    np.testing.assert_allclose(back, forward_kinematics(Y).markers, atol=1e-9)
    # a walk's limbs move: the exchange is another pose, not the same one relabelled
    assert np.abs(Mx - M).max() > 0.2


def test_heading_model_of_known_motions():
    # two clips walking straight at 1.2 m/s forward plus 0.3 m/s sideways, two headings:
    # s = mean(f . v) = 1.2, sigma^2 = mean |v - s f|^2 / 2 = 0.3^2 / 2
    clips = []
    for angle in (0.3, 2.0):
        Y = np.zeros((60, 47))
        Y[:, 3:] = np.tile([1.0, 0, 0, 0], 11)
        Y[:, 3:7] = quat.from_rotation(Rotation.from_rotvec([0, angle, 0]))
        f = track3d.facing(Y[0])
        v = 1.2 * f + 0.3 * np.array([-f[1], f[0]])
        t = np.arange(60) / 30.0
        Y[:, 0], Y[:, 2] = v[0] * t, v[1] * t
        clips.append(Y)
    h = track3d.heading_model(clips, [30.0, 30.0])
    assert h.speed == pytest.approx(1.2, rel=1e-6)
    assert h.sigma == pytest.approx(0.3 / np.sqrt(2), rel=1e-6)


def test_heading_prior_is_the_gaussian_density_of_the_velocity():
    from scipy.stats import multivariate_normal
    rng = np.random.default_rng(4)
    T, K = 4, 5
    Y = np.zeros((T, K, 47))
    Y[..., 3:] = np.tile([1.0, 0, 0, 0], 11)
    Y[..., 3:7] = quat.from_rotation(Rotation.from_rotvec(
        rng.normal(0, [0.2, 2.0, 0.2], (T * K, 3)))).reshape(T, K, 4)
    v = rng.normal(0, 1, (T, 2))
    ray = rng.normal(0, 1, (T, 2))
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    h = track3d.Heading(0.8, 0.15)
    prior = h.log_prior(Y, v, ray, depth_noise=0.3, noise=0.05)
    for t in range(T):
        r = ray[t][:, None]
        cov = 0.15 ** 2 * np.eye(2) + 0.3 ** 2 * r @ r.T + 0.05 ** 2 * (np.eye(2) - r @ r.T)
        dens = [multivariate_normal(0.8 * track3d.facing(Y[t, k]), cov).logpdf(v[t])
                for k in range(K)]
        np.testing.assert_allclose(prior[t] - prior[t, 0], np.array(dens) - dens[0],
                                   atol=1e-9)


def test_velocity_noise_of_a_noisy_steady_walk():
    rng = np.random.default_rng(5)
    T, fps, sd = 3000, 30.0, 0.05
    p = np.zeros((T, 3))
    p[:, 0] = 1.0 * np.arange(T) / fps                         # 1 m/s along x
    v_true = track3d.pelvis_velocity(p, fps)
    np.testing.assert_allclose(v_true, [[1.0, 0.0]] * T, atol=1e-9)   # ends stay steady
    noisy = p + rng.normal(0, sd, p.shape)
    err = track3d.pelvis_velocity(noisy, fps) - v_true
    measured = np.sqrt(np.mean(err[100:-100] ** 2))
    assert track3d.velocity_noise(noisy, fps) == pytest.approx(measured, rel=0.15)


def test_heading_prior_tells_the_walker_from_its_depth_mirror():
    Y, cam = _walk_in_view()
    T = len(Y)
    mirrored = track3d.depth_mirror(Y, cam.centre)
    swap = np.random.default_rng(6).random(T) < 0.5         # the candidates in either order
    poses = np.stack([np.where(swap[:, None], mirrored, Y),
                      np.where(swap[:, None], Y, mirrored)], 1)
    ray = (Y[:, :3] - cam.centre)[:, [0, 2]]
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    h = track3d.Heading(0.76, 0.14)
    prior = h.log_prior(poses, track3d.pelvis_velocity(Y[:, :3], 30.0), ray, 0.1, 0.0)
    path = track3d.combine_runs(poses, prior, 0.4)          # the image can't tell them
    np.testing.assert_array_equal(path, swap.astype(int))   # the walker every frame


def test_smoothing_keeps_a_steady_motion_and_removes_jitter():
    from stages.body.skeleton import forward_kinematics
    T, fps = 40, 30.0
    Y = np.zeros((T, 47))
    Y[:, 3:] = np.tile([1.0, 0, 0, 0], 11)
    Y[:, 0] = 1.2 * np.arange(T) / fps                        # walking along x
    Y[:, 3:7] = quat.from_rotation(Rotation.from_rotvec([0, 0.4, 0]))
    flipped = Y.copy()
    flipped[5:9, 3:7] *= -1                                   # the same rotations
    smooth = track3d.smooth_track(flipped, fps, 0.1)
    np.testing.assert_allclose(forward_kinematics(smooth).markers,
                               forward_kinematics(Y).markers, atol=1e-9)
    noisy = Y.copy()
    noisy[:, :3] += np.random.default_rng(7).normal(0, 0.05, (T, 3))
    err = lambda Z: np.sqrt(np.mean((Z[:, :3] - Y[:, :3]) ** 2))
    assert err(track3d.smooth_track(noisy, fps, 0.1)) < 0.6 * err(noisy)
    np.testing.assert_array_equal(track3d.smooth_track(noisy, fps, 0.0), noisy)


def test_segment_distance_against_dense_sampling_of_the_trapezoid_axis():
    rng = np.random.default_rng(8)
    N, K, P = 3, 40, 4
    points = rng.uniform(0, 100, (N, K, 2))
    ends = rng.uniform(0, 100, (N, P, 2, 2))
    ends[0, 0, 1] = ends[0, 0, 0]                             # a part seen end-on
    radii = rng.uniform(1, 10, (N, P, 2))
    got = chamfer.segment_distance(points, ends, radii)
    t = np.linspace(0, 1, 20001)                              # the axis, densely
    axis = ends[:, :, None, 0] + t[:, None] * (ends[:, :, None, 1] - ends[:, :, None, 0])
    r = radii[..., :1] + t * (radii[..., 1:] - radii[..., :1])          # (N, P, S)
    for n in range(N):
        for k in range(K):
            d = np.linalg.norm(points[n, k, None, None] - axis[n], axis=-1)  # (P, S)
            closest = np.argmin(d, axis=1)
            want = d[np.arange(P), closest] - r[n, np.arange(P), closest]
            np.testing.assert_allclose(got[n, k], want, atol=0.02)


def test_smoothing_ends_and_short_clips():
    # a steady walk stays steady however short the clip (the kernel spans 4 sigma)
    for T in (2, 3, 5, 10):
        p = np.zeros((T, 3))
        p[:, 0] = 1.0 * np.arange(T) / 30.0
        np.testing.assert_allclose(track3d.pelvis_velocity(p, 30.0), [[1.0, 0.0]] * T,
                                   atol=1e-9)
    # the end frames are smoothed too: their jitter shrinks like the others'
    rng = np.random.default_rng(9)
    x = rng.normal(0, 1.0, (2000, 40, 1))                     # 2000 clips of noise
    s = np.stack([track3d._smooth(c, 3.0) for c in x])
    ends = np.sqrt(np.mean(s[:, [0, -1]] ** 2))
    middle = np.sqrt(np.mean(s[:, 15:25] ** 2))
    assert ends < 0.75 and middle < 0.35                      # raw: 1.0


def test_chamfer_maps_are_read_at_the_cameras_pixel_centres():
    # Camera.project puts pixel (u, v)'s centre at integer (u, v) (OpenCV); the distance
    # maps must be read so, or every pose is fitted half a pixel off
    img = np.zeros((20, 30), np.float32)
    img[7, 12] = 1.0
    pts = np.array([[12.0, 7.0], [12.4, 6.6], [11.6, 7.4], [12.6, 7.0], [13.0, 8.0]])
    np.testing.assert_array_equal(chamfer._lookup(img, pts, -1.0), [1, 1, 1, 0, 0])
    np.testing.assert_allclose(chamfer._bilinear(img, pts[:1], -1.0), [1.0])
    np.testing.assert_allclose(chamfer._bilinear(img, np.array([[12.5, 7.0], [12.0, 7.25]]),
                                                 -1.0), [0.5, 0.75])
    fg = np.zeros((20, 30))
    fg[7, 12] = 1.0
    cf = chamfer.chamfer_features(fg, np.zeros((20, 30), bool), chamfer.ChamferConfig(),
                                  np.random.default_rng(0))
    np.testing.assert_array_equal(cf.fg_points, [[12.0, 7.0]])
    assert cf.fg_dist[7, 12] == 0 and abs(cf.fg_dist[7, 14] - 2) < 0.1


def test_chamfer_lookup_off_the_image_and_at_nan_against_a_per_point_reference():
    # nearest-pixel reads, one point at a time: round half up, the outside value off
    # the image (the last pixel's half-width still in) and at NaN or inf
    rng = np.random.default_rng(3)
    img = rng.random((6, 9)).astype(np.float32)
    pts = np.concatenate([rng.uniform(-2, 11, (60, 2)),
                          [[-0.5, 0.0], [-0.51, 0.0], [8.49, 5.49], [8.5, 0.0], [0.0, 5.5],
                           [np.nan, 1.0], [1.0, np.nan], [np.inf, 1.0], [1.0, -np.inf]]])
    want = []
    for x, y in pts:
        i, j = (int(np.floor(y + 0.5)), int(np.floor(x + 0.5))) if np.isfinite([x, y]).all() \
            else (-1, -1)
        want.append(float(img[i, j]) if 0 <= i < 6 and 0 <= j < 9 else 7.0)
    got = chamfer._lookup(img, pts.reshape(3, -1, 2), 7.0)
    assert got.dtype == np.float64 and got.shape == (3, 23)
    np.testing.assert_array_equal(got.reshape(-1), want)
    # a window of the image starting at pixel (x0, y0) = (2, 1), read in the frame's
    # pixels: the same values inside it, the outside value beyond it
    win = chamfer._lookup(img[1:5, 2:8], pts, 7.0, np.array([2.0, 1.0]))
    i, j = np.floor(pts[:, 1] + 0.5), np.floor(pts[:, 0] + 0.5)
    inside = (i >= 1) & (i < 5) & (j >= 2) & (j < 8)
    assert inside.sum() > 5
    np.testing.assert_array_equal(win[inside], np.asarray(want)[inside])
    assert np.all(win[~inside] == 7.0)


def test_edges_away_from_the_foreground_are_left_out():
    # a person-shaped blob with its outline as edges, and a scene edge far from it:
    # with the band only the person's edges remain; without it both
    fg = np.zeros((60, 80))
    fg[10:50, 20:30] = 1.0
    edges = np.zeros((60, 80), bool)
    edges[10:50, 19] = edges[10:50, 30] = True      # the blob's sides
    edges[5:55, 60] = True                          # the scene's
    rng = np.random.default_rng(0)
    banded = chamfer.chamfer_features(fg, edges, chamfer.ChamferConfig(edge_band_px=3),
                                      rng).full("edge_dist", np.inf)
    plain = chamfer.chamfer_features(fg, edges, chamfer.ChamferConfig(edge_band_px=0),
                                     rng).full("edge_dist", np.inf)
    assert plain[30, 60] == 0 and banded[30, 60] > 25
    assert banded[30, 19] == banded[30, 30] == 0
    np.testing.assert_allclose(banded[:, :40], plain[:, :40], atol=1e-6)


def test_the_maps_window_has_the_whole_frames_distances():
    # chamfer_features transforms only the maps' window: within it the distances must
    # be the whole frame's (to float rounding), also for a person at the image border
    # and edges inside and beside the silhouette
    config = chamfer.ChamferConfig(edge_band_px=3)
    for left in (40, 0):                                  # inside the frame; at its edge
        fg = np.zeros((240, 320))
        fg[20:100, left:left + 20] = 1.0
        fg[60:64, left + 20:left + 45] = 1.0              # an arm
        edges = np.zeros(fg.shape, bool)
        edges[20:100, left + 10] = True                   # inside the silhouette
        edges[20:100, left + 21] = True                   # beside it
        edges[18, left:left + 20] = True                  # above its top, in the band
        f = chamfer.chamfer_features(fg, edges, config, np.random.default_rng(0))
        mask = fg > config.fg_threshold
        whole_fg = chamfer.distance_to(mask, config.truncate_px)
        whole_edge = chamfer.distance_to(chamfer.person_edges(edges, mask, 3),
                                         config.truncate_px)
        x0, y0 = f.origin.astype(int)
        window = (slice(y0, y0 + f.fg_dist.shape[0]), slice(x0, x0 + f.fg_dist.shape[1]))
        assert f.fg_dist.size < 0.5 * fg.size                      # a window, not the frame
        np.testing.assert_allclose(f.fg_dist, whole_fg[window], atol=1e-4)
        np.testing.assert_allclose(f.edge_dist, whole_edge[window], atol=1e-4)


def test_mean_distance_and_the_poor_fit_warning(rendered):
    # the weighted mean of the three Chamfer terms: well under a pixel at the true pose,
    # many pixels for the pose moved off its silhouette; frames above POOR_FIT_PX warn
    Y, cam, cf = rendered
    from monopose_cli.track_job import POOR_FIT_PX, fit_lines, fit_summary
    cc = chamfer.ChamferConfig()
    moved = Y.copy()
    moved[0] += 0.5                                   # half a metre aside
    poses = np.stack([Y, moved])
    d = chamfer.mean_distance(poses, cam, cf, cc)
    c = chamfer.chamfer_costs(poses, cam, cf, cc)
    np.testing.assert_allclose(d, (c["silhouette"] + 2 * c["coverage"] + 0.5 * c["edge"]) / 3.5)
    assert d[0] < 1.0 and d[1] > 2 * POOR_FIT_PX, d
    good = fit_summary(np.array([0.3, 0.4, np.nan, 0.5]))
    assert good == {"fit_median_px": 0.4, "poor_frames": 0, "fit_frames": 3}
    assert [warn for _, warn in fit_lines(good)] == [False]
    bad = fit_summary(np.array([0.3, 5.0, 6.0, 0.2]))
    assert bad["poor_frames"] == 2 and [warn for _, warn in fit_lines(bad)] == [False, True]
    assert fit_lines(fit_summary(None)) == []


def test_refining_several_frames_in_one_batch_is_each_frames_own_fit():
    # fit2d.refine_frames puts the candidates of several frames in one LM batch, each
    # row read against its own frame's maps (chamfer.FrameRows): the result must be
    # the per-frame refine_to_image exactly, also for a frame with fewer foreground
    # samples (a batch of its own) and with frames whose map windows differ
    import dataclasses

    from stages import fit2d

    clip, cam, frames = rendered_features("walker/turn_left1", slice(0, 30), (4, 16, 28))
    config = chamfer.ChamferConfig()
    frames.append(dataclasses.replace(frames[1], fg_points=frames[1].fg_points[:50]))
    assert len({tuple(f.origin) for f in frames[:3]}) == 3      # three different windows
    rng = np.random.default_rng(3)
    Y0 = np.stack([np.stack([clip.Y[t]] + perturbed(clip.Y[t], rng)[:2])
                   for t in (4, 16, 28, 16)])                          # (4, 3, 47)
    sigmas = fit2d.prior_sigmas(0.3)
    batched = fit2d.refine_frames(Y0, cam, frames, config, 1.0, 4, sigmas)
    alone = np.stack([fit2d.refine_to_image(Y, cam, f, config, 1.0, 4, sigmas)
                      for Y, f in zip(Y0, frames)])
    assert np.abs(alone - Y0).max() > 1e-3                              # the fits move
    np.testing.assert_array_equal(batched, alone)
    # and a frame's rows read its own maps: the residuals of a mixed batch
    rows = chamfer.frame_rows(frames[:3], [3, 3, 3])
    np.testing.assert_array_equal(
        chamfer.chamfer_residuals(Y0[:3].reshape(9, -1), cam, rows, config),
        np.concatenate([chamfer.chamfer_residuals(Y, cam, f, config)
                        for Y, f in zip(Y0[:3], frames[:3])]))
    with pytest.raises(ValueError, match="foreground samples"):
        chamfer.frame_rows(frames[1:], [1, 1, 1])


def test_the_combination_leaves_its_candidates_for_a_width_pass():
    # with track.width_resmooth off, a width pass fits and combines the same smoother
    # runs again with other radii: combine_candidates must leave its candidates as
    # they were (poses unfitted, unscored), and fit them anew with the radii it is given
    import dataclasses

    from monopose_cli.track_job import TrackScene, combine_candidates

    frames = np.arange(4, 10, 2)
    clip, cam, feats = rendered_features("walker/turn_left1", slice(0, 9), frames)
    truth = clip.Y[frames]
    aside = truth.copy()
    aside[:, 0] += 0.08                                    # 8 cm to the side
    candidates = [track3d.TrackResult(pose=Y.copy(), particles=np.repeat(Y[:, None], 3, 1),
                                      weights=np.full((len(Y), 3), 1 / 3))
                  for Y in (aside, truth)]
    before = [dataclasses.replace(c, pose=c.pose.copy()) for c in candidates]
    scene = TrackScene(cam, feats, np.ones(len(frames), bool), None, None, clip.fps, 1, False)
    config = track3d.TrackConfig(refine_iter=3)
    res, smoothed, path = combine_candidates(scene, candidates, config, chamfer.ChamferConfig())
    for c, b in zip(candidates, before):
        np.testing.assert_array_equal(c.pose, b.pose)
        assert c.log_likelihood is None
    np.testing.assert_array_equal(smoothed, np.stack([aside, truth], 1))
    assert np.all(path == 1)                               # the true poses explain the frames
    assert np.abs(res.pose - truth).max() > 1e-4           # ... fitted to them
    wide = combine_candidates(scene, candidates, config,
                              chamfer.ChamferConfig(radius_scale=1.15))
    np.testing.assert_array_equal(wide[1], smoothed)       # the same candidates
    assert not np.array_equal(wide[0].pose, res.pose)      # fitted with the wider radii


def test_the_combination_takes_a_candidates_limb_exchange_when_the_image_says_so():
    # one candidate per frame, the true pose's limb exchange (arms and legs swung the
    # other way): with track.limb_exchanges its exchange, the true pose, joins the
    # combination (path index 2K + k) and explains the frames; chosen_smoothed decodes it
    from monopose_cli.track_job import TrackScene, chosen_smoothed, combine_candidates
    from stages.body.skeleton import forward_kinematics

    frames = np.arange(20, 28)
    clip, cam, feats = rendered_features("walker/turn_left1", slice(0, 28), frames)
    truth = clip.Y[frames]
    wrong = track3d.limb_exchange(truth)
    candidates = [track3d.TrackResult(pose=wrong, particles=wrong[:, None],
                                      weights=np.ones((len(frames), 1)))]
    heading = track3d.Heading(0.9, 0.17)
    scene = TrackScene(cam, feats, np.ones(len(frames), bool), None, heading, clip.fps, 1,
                       False)
    for exchanges, taken in ((False, {0, 1}), (True, {2})):
        config = track3d.TrackConfig(refine_iter=0, limb_exchanges=exchanges)  # no fit
        res, smoothed, path = combine_candidates(scene, candidates, config,
                                                 chamfer.ChamferConfig())
        assert set(path.tolist()) <= taken
    np.testing.assert_allclose(chosen_smoothed(smoothed, path, cam, config),
                               track3d.normalise_pose(truth), atol=1e-9)
    np.testing.assert_allclose(forward_kinematics(res.pose).markers,
                               forward_kinematics(truth).markers, atol=1e-9)


def test_width_passes_settle_on_the_measurements_fixed_point():
    # a person 30% broader than the model: a track with radii rho measures
    # m(rho) = 1.3 - 0.2 (1.3 - rho) (too narrow radii: too near, measured narrower),
    # whose fixed point is 1.3
    from monopose_cli.track_job import settle_width
    used = []
    state = {"rho": 1.0}

    def measure():
        return 1.3 - 0.2 * (1.3 - state["rho"])

    def track_with(rho):
        used.append(rho)
        state["rho"] = rho

    config = track3d.TrackConfig(width_tolerance=0.05, width_settle=0.02, width_passes=4)
    rho, measured = settle_width(measure, track_with, 1.0, config)
    assert used == pytest.approx([1.24, 1.288])            # 1.24 -> 1.288 -> 1.2976: settled
    assert rho == pytest.approx(1.288) and measured == pytest.approx(1.2976)
    # a body within the tolerance of the model is not tracked again, however the
    # measurements would move later
    used.clear(), state.update(rho=1.0)
    assert settle_width(lambda: 1.04, track_with, 1.0, config) == (1.0, 1.04) and not used
    # at most width_passes measurements, and none without fit_width
    used.clear(), state.update(rho=1.0)
    settle_width(lambda: 1.0 + 0.1 * (len(used) + 1), track_with, 1.0,
                 track3d.TrackConfig(width_passes=3))
    assert used == pytest.approx([1.1, 1.2, 1.3])
    used.clear()
    assert settle_width(measure, track_with, 1.0, track3d.TrackConfig(fit_width=False))[0] == 1.0
    assert not used


def test_a_round_without_the_refit_is_the_smoothing_alone():
    # track.refit_root_m = 0 (walking.toml): the round's second half, the fit to the
    # images between two smoothings, is skipped and no image is read; with it (the
    # default, dancing) the smoothed poses are fitted to their frames, so they explain
    # them better than the smoothing alone
    import dataclasses

    from monopose_cli.track_job import smooth_and_refit
    T = 6
    clip, cam, feats = rendered_features("walker/turn_left1", slice(0, T), list(range(T)))
    Y = clip.Y[:T].copy()
    Y[:, 2] += np.random.default_rng(9).normal(0, 0.1, T)     # jitter in depth
    config, chamfer_config = track3d.TrackConfig(), chamfer.ChamferConfig()
    smoothed = track3d.smooth_track(Y, clip.fps, config.smooth_s)
    off = smooth_and_refit(Y, cam, None, None, chamfer_config,
                           dataclasses.replace(config, refit_root_m=0.0), clip.fps, 1,
                           False, None)
    np.testing.assert_array_equal(off, smoothed)
    on = smooth_and_refit(Y, cam, feats, np.ones(T, bool), chamfer_config, config,
                          clip.fps, 1, False, None)
    assert np.abs(on - smoothed).max() > 1e-3
    px = lambda Z: np.mean([chamfer.mean_distance(Z[t][None], cam, feats[t],
                                                  chamfer_config)[0] for t in range(T)])
    assert px(on) < px(smoothed)


def test_the_outline_edges_tell_a_pose_from_its_depth_mirror():
    # a pose and its depth mirror project alike but draw their limbs in the opposite
    # depth order: the true pose's visible outline lies on the frame's edges, the
    # mirror's less so (a frame without a person costs 0)
    from monopose_cli.track_job import TrackScene
    T = 8
    clip, cam, feats = rendered_features("walker/turn_left1", slice(0, T), list(range(T)))
    truth = clip.Y[:T]
    mirror = track3d.normalise_pose(track3d.depth_mirror(truth, cam.centre))
    person = np.ones(T, bool)
    person[5] = False
    scene = TrackScene(cam, feats, person, None, None, clip.fps, 1, False)
    costs = scene.likelihood(chamfer.ChamferConfig()).frames(np.stack([truth, mirror], 1),
                                                             edges=True)[1]
    assert np.all(costs[5] == 0)
    ok = person
    assert np.all(costs[ok, 0] + 0.3 < costs[ok, 1])
    np.testing.assert_allclose(costs[0], [chamfer.edge_term(chamfer.point_distances(
        Y[None], cam, feats[0], chamfer.ChamferConfig(), dtype=np.float32))[0]
        for Y in (truth[0], mirror[0])])


def test_the_combination_reads_a_depth_mirror_right_by_the_outline_edges():
    # one candidate per frame, the true pose's depth mirror, and a heading prior that
    # points the wrong way (as the velocity does at a turn's end): without
    # track.reading_edge_weight the combination keeps the mirror (path index 0), with
    # it the depth mirror of that candidate (index 1, the true pose) wins on the edges
    from monopose_cli.track_job import TrackScene, chosen_smoothed, combine_candidates

    frames = np.arange(20, 28)
    clip, cam, feats = rendered_features("walker/turn_left1", slice(0, 28), frames)
    truth = clip.Y[frames]
    wrong = track3d.normalise_pose(track3d.depth_mirror(truth, cam.centre))
    candidates = [track3d.TrackResult(pose=wrong, particles=wrong[:, None],
                                      weights=np.ones((len(frames), 1)))]
    wrong_way = track3d.Heading(-0.3, 0.17)
    scene = TrackScene(cam, feats, np.ones(len(frames), bool), None, wrong_way, clip.fps,
                       1, False)
    for weight, taken in ((0.0, 0), (30.0, 1)):
        config = track3d.TrackConfig(refine_iter=0, reading_edge_weight=weight)  # no fit
        res, smoothed, path = combine_candidates(scene, candidates, config,
                                                 chamfer.ChamferConfig())
        assert np.all(path == taken), (weight, path)
    np.testing.assert_allclose(chosen_smoothed(smoothed, path, cam, config),
                               track3d.normalise_pose(truth), atol=1e-9)
