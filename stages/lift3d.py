"""From 2D body pose X to a distribution over 3D pose Y (paper §5).

p(Y | X) = p(Xi | X) p(Gamma | X) p(theta | X): two independent Mixtures of Experts,
one for the joint rotations theta (camera independent) and one for the body's
orientation Gamma relative to the camera; the position Xi follows analytically
from the 2D body's scale.

One model serves any calibrated camera. The 2D pose is first expressed in a
*virtual camera*: the same camera centre, rotated to look straight at the pelvis
with no roll about gravity (the world's up). Every training view is such a camera,
so the features do not depend on where the person stands in the image, on the
real camera's focal length, tilt or roll, or on its lens distortion (image points
are undistorted first). Gamma is learned relative to that virtual camera and
turned back into the world with R.

MoE input per part (§5, footnote 1: angles as (cos, sin), inputs standardised):
position of the part centre relative to the pelvis divided by the body scale,
(cos phi, sin phi) and the foreshortening; optionally the log ratio of the part's
scale to the body scale (a depth cue that is reliable only in ground-truth 2D).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .body import quaternion as quat
from .body.camera import Camera, look_at_rotation
from .body.skeleton import (GAMMA, MARKER_INDEX, N_PARTS, PART_LENGTHS, PART_MIRROR, THETA,
                            XI, Y_DIM, forward_kinematics, lowest_ankle, mirror_pose,
                            part_endpoints)
from .body.state2d import SCALE, endpoints_from_states
from .moe import MixtureOfExperts
from .nbp import inverse_cdf

N_JOINT_QUATS = 10


# ----------------------------------------------------------------- features
def virtual_features(ends: np.ndarray, scales: np.ndarray, up: np.ndarray,
                     part_scale: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """MoE input features from part axes in undistorted normalised coordinates.

    Parameters
    ----------
    ends : ndarray of shape (N, 10, 2, 2)
        Proximal and distal axis points, normalised image coordinates (x/z, y/z).
    scales : ndarray of shape (N, 10)
        Part scales in normalised units (1 / depth), i.e. pixels per metre / focal.
    up : ndarray of shape (N, 3) or (3,)
        The world's up direction in camera coordinates (R @ [0, 1, 0]).
    part_scale : bool
        Append log(s_i / s_body) per part.

    Returns
    -------
    features : ndarray of shape (N, 50) (or (N, 60) with part_scale)
    R_v : ndarray of shape (N, 3, 3)
        Camera-to-virtual-camera rotations.
    ends_v : ndarray of shape (N, 10, 2, 2)
        The axis points in the virtual camera's normalised coordinates.
    """
    N = ends.shape[0]
    rays = np.concatenate([ends, np.ones(ends.shape[:-1] + (1,))], axis=-1)  # (N,P,2,3)
    up = np.broadcast_to(np.asarray(up, float), (N, 3))
    R_v = look_at_rotation(rays[:, 0, 0], up)                  # looks at the pelvis
    rv = np.einsum("nij,npej->npei", R_v, rays)
    ends_v = rv[..., :2] / rv[..., 2:]
    # a part at depth z along ray r (r_z = 1) has virtual depth z (R_v r)_z
    centre_ray = rays.mean(axis=2)
    s_v = scales / np.einsum("nj,npj->np", R_v[:, 2], centre_ray)
    s_body = np.nanmean(s_v, axis=1)                            # (N,)
    mid = ends_v.mean(axis=2)
    rel = (mid - ends_v[:, :1, 0]) / s_body[:, None, None]     # metres at body depth
    d = ends_v[:, :, 1] - ends_v[:, :, 0]
    length = np.linalg.norm(d, axis=-1)
    phi = np.arctan2(d[..., 1], d[..., 0])
    fs = length / (s_v * PART_LENGTHS)
    cols = [rel[..., 0], rel[..., 1], np.cos(phi), np.sin(phi), fs]
    if part_scale:
        cols.append(np.log(s_v / s_body[:, None]))
    feats = np.stack(cols, axis=-1).reshape(N, -1)
    return feats, R_v, ends_v


def image_features(X: np.ndarray, camera: Camera, part_scale: bool = False):
    """:func:`virtual_features` of 2D states X (N, 10, 5) in ``camera``'s pixels."""
    ends_px = endpoints_from_states(X)
    ends = camera.normalised(ends_px)
    scales = X[..., SCALE] / camera.focal
    return virtual_features(ends, scales, camera.R[:, 1], part_scale)


# ------------------------------------------------------------ training pairs
@dataclass(frozen=True)
class ViewSampling:
    """Virtual training cameras around each training pose (paper §5, §7).

    Each pose is seen from ``views_per_pose`` cameras at random azimuths (all around
    the body), elevations and distances, looking at the pelvis.
    """

    views_per_pose: int = 64
    elevation_deg: tuple = (-10.0, 40.0)
    distance_m: tuple = (3.0, 9.0)
    mirror: bool = True
    seed: int = 0
    noise_px: float = 0.0     # 2D noise on the training inputs (px at 600 px focal, 5 m)


@dataclass
class TrainingPairs:
    """(X, Y) pairs for the two experts' models.

    Attributes
    ----------
    features : ndarray of shape (N, F)
    theta : ndarray of shape (N, 40)
    gamma : ndarray of shape (N, 4)
        Orientation relative to the virtual camera, w >= 0.
    """

    features: np.ndarray
    theta: np.ndarray
    gamma: np.ndarray


@dataclass
class VirtualViews:
    """Training poses seen from virtual cameras looking at the pelvis.

    Attributes
    ----------
    poses : ndarray of shape (T, 47)
        The poses (mirrored copies appended when asked).
    R : ndarray of shape (T, V, 3, 3)
        World-to-camera rotations.
    eye : ndarray of shape (T, V, 3)
        Camera centres, world.
    ends : ndarray of shape (T, V, 10, 2, 2)
        Part axis endpoints in normalised image coordinates (focal 1).
    depths : ndarray of shape (T, V, 10)
        Camera depth of each part's axis midpoint (metres); scales are 1 / depths.
    """

    poses: np.ndarray
    R: np.ndarray
    eye: np.ndarray
    ends: np.ndarray
    depths: np.ndarray


def virtual_views(poses: np.ndarray, views: ViewSampling) -> VirtualViews:
    """Every pose seen from ``views.views_per_pose`` cameras at random azimuths (all
    around the body), elevations and distances, plus mirrored copies."""
    poses = np.asarray(poses, float)
    if views.mirror:
        poses = np.concatenate([poses, mirror_pose(poses)])
    rng = np.random.default_rng(views.seed)
    T, V = len(poses), views.views_per_pose
    pts = forward_kinematics(poses).points                        # (T, 16, 3)
    az = rng.uniform(0, 2 * np.pi, (T, V))
    el = np.radians(rng.uniform(*views.elevation_deg, (T, V)))
    dist = rng.uniform(*views.distance_m, (T, V))
    offset = np.stack([np.cos(el) * np.cos(az), np.sin(el), -np.cos(el) * np.sin(az)], -1)
    pelvis = pts[:, None, 0]                                      # (T, 1, 3)
    eye = pelvis + dist[..., None] * offset                       # (T, V, 3)
    R = look_at_rotation(pelvis - eye, np.array([0.0, 1.0, 0.0])) # (T, V, 3, 3)
    ends3d = part_endpoints(pts)                                  # (T, P, 2, 3)
    pc = np.einsum("tvij,tvpej->tvpei", R, ends3d[:, None] - eye[:, :, None, None])
    return VirtualViews(poses=poses, R=R, eye=eye, ends=pc[..., :2] / pc[..., 2:],
                        depths=pc.mean(axis=-2)[..., 2])


def training_pairs(poses: np.ndarray, views: ViewSampling,
                   part_scale: bool = False) -> TrainingPairs:
    """(X, Y) pairs: every training pose seen from many virtual cameras, plus
    mirrored copies (:func:`virtual_views`).

    Parameters
    ----------
    poses : ndarray of shape (T, 47)
    """
    vv = virtual_views(poses, views)
    T, V = vv.R.shape[:2]
    n = T * V
    ends = vv.ends.reshape(n, N_PARTS, 2, 2)
    if views.noise_px > 0:
        # the 2D poses the MoE will meet are found by the 2D stage, not given: train
        # on inputs perturbed like them (isotropic noise on every part endpoint, in
        # pixels of a 600 px focal camera at 5 m, scaled with each view's distance)
        rng = np.random.default_rng(views.seed + 1)
        depth = vv.depths.reshape(n, N_PARTS).mean(axis=1)
        sigma = views.noise_px / 600.0 * 5.0 / depth
        ends = ends + rng.standard_normal(ends.shape) * sigma[:, None, None, None]
    feats, R_v, _ = virtual_features(ends,
                                     1.0 / vv.depths.reshape(n, N_PARTS),
                                     vv.R.reshape(n, 3, 3)[:, :, 1], part_scale)
    R_root = quat.to_matrix(vv.poses[:, GAMMA])                   # (T, 3, 3)
    R_gamma = R_v.reshape(T, V, 3, 3) @ vv.R @ R_root[:, None]
    gamma = quat.align_signs(quat.from_matrix(R_gamma.reshape(n, 3, 3)))
    theta = np.repeat(vv.poses[:, THETA], V, axis=0)
    return TrainingPairs(features=feats, theta=theta, gamma=gamma)


# ------------------------------------------------------------ the predictor
def expected_quaternions(model: MixtureOfExperts, feats: np.ndarray,
                         n_quats: int) -> np.ndarray:
    """E[q | X] for outputs made of ``n_quats`` quaternions, normalised.

    Before the gate-weighted sum, each expert's quaternions are put on the
    hemisphere of the most probable expert's, so that q and -q do not cancel.
    """
    g = model.gate_posteriors(feats)                             # (N, M)
    means = model.expert_means(feats)                            # (N, M, 4q)
    N, M, _ = means.shape
    q = means.reshape(N, M, n_quats, 4)
    top = q[np.arange(N), np.argmax(g, axis=1)]                  # (N, q, 4)
    q = quat.align_signs(q, top[:, None])
    mean = np.einsum("nk,nkqd->nqd", g, q)
    return quat.align_signs(quat.normalise(mean)).reshape(N, n_quats * 4)


def solve_root_position(rel_points: np.ndarray, image_points: np.ndarray,
                        ground: tuple | None = None) -> np.ndarray:
    """Position of the root in the virtual camera from the 2D body's extent.

    Each body point P_j (relative to the root, virtual camera axes) seen at
    normalised image position (u_j, v_j) gives two equations linear in the root
    position T:  T_x - u_j T_z = u_j P_jz - P_jx  and  T_y - v_j T_z = v_j P_jz - P_jy,
    solved in least squares; the depth T_z is set by the 2D body's scale.

    With ``ground`` = (up (N, 3), offset (N,), foot (N, 3), weight): the world's ground
    plane y = 0 seen from the virtual camera (world height of a virtual-camera point x
    is up . x - offset) and the lowest foot point relative to the root, at the train
    clips' typical height h folded into ``offset``; one more equation
    weight * (up . (T + foot)) = weight * offset puts the feet on the ground, so the
    depth also follows from where the feet are in the image (much steadier than the
    scale of a noisy 2D pose).

    Parameters
    ----------
    rel_points : ndarray of shape (N, J, 3)
    image_points : ndarray of shape (N, J, 2); NaN rows are ignored
    ground : tuple, optional

    Returns
    -------
    ndarray of shape (N, 3)
    """
    ok = np.all(np.isfinite(image_points), axis=-1).astype(float)  # (N, J)
    u, v = np.nan_to_num(image_points[..., 0]), np.nan_to_num(image_points[..., 1])
    P = rel_points
    N, J = u.shape
    A = np.zeros((N, J, 2, 3))
    A[:, :, 0, 0] = 1.0
    A[:, :, 0, 2] = -u
    A[:, :, 1, 1] = 1.0
    A[:, :, 1, 2] = -v
    b = np.stack([u * P[..., 2] - P[..., 0], v * P[..., 2] - P[..., 1]], axis=-1)
    A = A * ok[..., None, None]
    b = b * ok[..., None]
    AtA = np.einsum("njai,njak->nik", A, A)
    Atb = np.einsum("njai,nja->ni", A, b)
    if ground is not None:
        up, offset, foot, w = ground
        AtA = AtA + w * w * np.einsum("ni,nk->nik", up, up)
        Atb = Atb + w * w * up * (offset - np.einsum("ni,ni->n", up, foot))[:, None]
    return np.linalg.solve(AtA + 1e-12 * np.eye(3), Atb[..., None])[..., 0]


@dataclass
class PosePredictor:
    """p(Y | X) = p(Xi | X) p(Gamma | X) p(theta | X) (paper §5).

    Attributes
    ----------
    theta_model : MixtureOfExperts
        p(theta | X), outputs 10 joint quaternions (40).
    gamma_model : MixtureOfExperts
        p(Gamma | X), output the orientation relative to the virtual camera (4).
    part_scale : bool
        Whether the features include per-part scale ratios.
    ground_height, ground_weight : float
        The feet-on-the-ground equation of :func:`solve_root_position` (world ground
        plane y = 0, FORMATS.md); off when ``ground_weight`` is 0 or no height is known.
    """

    theta_model: MixtureOfExperts
    gamma_model: MixtureOfExperts
    part_scale: bool = False
    ground_height: float | None = None   # typical height of the lowest ankle (train clips)
    ground_weight: float = 0.0           # weight of the feet-on-the-ground equation

    def features(self, X: np.ndarray, camera: Camera):
        return image_features(X, camera, self.part_scale)

    def to_world(self, theta: np.ndarray, gamma_v: np.ndarray, R_v: np.ndarray,
                 ends_v: np.ndarray, camera: Camera) -> np.ndarray:
        """World pose vectors (N, 47) from virtual-camera predictions.

        Xi is solved from the 2D body's extent (:func:`solve_root_position`);
        Gamma_world = R^T R_v^T Gamma_v; x_world = R^T (x_cam - t).
        """
        N = len(theta)
        Y = np.zeros((N, Y_DIM))
        Y[:, THETA] = theta
        Y[:, GAMMA] = gamma_v
        pts = forward_kinematics(Y).points
        rel = part_endpoints(pts).reshape(N, -1, 3)
        ground = None
        if self.ground_weight > 0 and self.ground_height is not None:
            up = np.einsum("nij,j->ni", R_v, camera.R[:, 1])        # world up, virtual axes
            # world height of virtual point x: up . x + (R^T (-t))_y = up . x - offset
            offset = camera.R[:, 1] @ camera.t + self.ground_height
            ankles = pts[:, [MARKER_INDEX["left_ankle"], MARKER_INDEX["right_ankle"]]]
            low = np.argmin(np.einsum("nkj,nj->nk", ankles, up), axis=1)
            foot = ankles[np.arange(N), low]
            ground = (up, np.full(N, offset), foot, self.ground_weight)
        T = solve_root_position(rel, ends_v.reshape(N, -1, 2), ground)
        pelvis_cam = np.einsum("nji,nj->ni", R_v, T)
        Y[:, XI] = (pelvis_cam - camera.t) @ camera.R
        R_world = camera.R.T @ np.swapaxes(R_v, 1, 2) @ quat.to_matrix(gamma_v)
        Y[:, GAMMA] = quat.align_signs(quat.from_matrix(R_world))
        return Y

    def predict(self, X: np.ndarray, camera: Camera) -> np.ndarray:
        """The expected pose E[Y | X] in the world, shape (N, 47).

        Parameters
        ----------
        X : ndarray of shape (N, 10, 5), 2D part states in ``camera``'s pixels
        """
        feats, R_v, ends_v = self.features(X, camera)
        theta = expected_quaternions(self.theta_model, feats, N_JOINT_QUATS)
        gamma = expected_quaternions(self.gamma_model, feats, 1)
        return self.to_world(theta, gamma, R_v, ends_v, camera)

    def predict_refined(self, X: np.ndarray, camera: Camera, sigma_px: float = 2.0,
                        n_iter: int = 15) -> np.ndarray:
        """E[Y | X] refined against the 2D part endpoints of X (see :mod:`stages.fit2d`),
        shape (N, 47)."""
        from .fit2d import refine_to_2d
        return refine_to_2d(self.predict(X, camera), endpoints_from_states(X), camera,
                            sigma_px=sigma_px, n_iter=n_iter)

    def sample(self, X: np.ndarray, camera: Camera, n_samples: int,
               rng: np.random.Generator) -> np.ndarray:
        """Samples Y ~ p(Y | X) in the world, shape (N, n_samples, 47)."""
        feats, R_v, ends_v = self.features(X, camera)
        N = len(feats)
        th, _ = self.theta_model.sample(feats, n_samples, rng)
        ga, _ = self.gamma_model.sample(feats, n_samples, rng)
        th = quat.align_signs(quat.normalise(th.reshape(N, n_samples, N_JOINT_QUATS, 4)))
        ga = quat.normalise(ga)
        rep = lambda a: np.repeat(a, n_samples, axis=0)
        Y = self.to_world(th.reshape(N * n_samples, -1), ga.reshape(N * n_samples, 4),
                          rep(R_v), rep(ends_v), camera)
        return Y.reshape(N, n_samples, Y_DIM)


def lowest_ankle_height(poses: np.ndarray) -> float:
    """The median height (m) of the lower ankle over poses (N, 47): where the feet are
    when the person stands on the ground plane y = 0."""
    return float(np.median(lowest_ankle(forward_kinematics(poses).points)))


def fit_predictor(pairs: TrainingPairs, theta_experts: int, theta_ridge: float,
                  gamma_experts: int, gamma_ridge: float, max_iter: int = 100,
                  seed: int = 0, part_scale: bool = False) -> PosePredictor:
    """Train p(theta | X) and p(Gamma | X), each with its own lambda (§5)."""
    th = MixtureOfExperts(theta_experts, theta_ridge, max_iter=max_iter, random_state=seed)
    ga = MixtureOfExperts(gamma_experts, gamma_ridge, max_iter=max_iter, random_state=seed)
    return PosePredictor(th.fit(pairs.features, pairs.theta),
                         ga.fit(pairs.features, pairs.gamma), part_scale)


# ------------------------------------------------------------ from 2D beliefs
@dataclass(frozen=True)
class BeliefSampling:
    """How many 3D proposals a frame gets from its 2D beliefs (``predict-moe RUN/``)."""

    train_noise_px: float = 8.0  # the pipeline's MoE is trained on 2D inputs this noisy
    poses_2d: int = 10        # 2D poses per frame: the most likely and draws from the beliefs
    per_pose: int = 5         # samples of p(Y | X) per 2D pose (and per mirrored reading)
    mirror: bool = True       # also the left/right-exchanged reading of every 2D pose
    ground_weight: float | None = -1.0  # the feet-on-the-ground equation of the depth
                              # solve (solve_root_position) at prediction; < 0: the model's
                              # own (train-moe's moe.ground_weight); None: the [predict]
                              # setting of the config of the model's action
    seed: int = 0

    @property
    def n_samples(self) -> int:
        return self.poses_2d * (1 + self.mirror) * self.per_pose


def draw_2d_poses(states: np.ndarray, weights: np.ndarray, n: int,
                  rng: np.random.Generator) -> np.ndarray:
    """2D poses drawn from the part beliefs of one frame, each part by its weights.

    Parameters
    ----------
    states : ndarray of shape (10, N, 5)
        Belief particles per part.
    weights : ndarray of shape (10, N)
    n : int

    Returns
    -------
    ndarray of shape (n, 10, 5)
    """
    P = states.shape[0]
    w = np.asarray(weights, float) + 1e-300
    cdf = np.cumsum(w / w.sum(axis=1, keepdims=True), axis=1)          # (P, N)
    idx = inverse_cdf(cdf, rng.random((n, P)))                         # (n, P)
    return states[np.arange(P)[None], idx]


def proposals_from_beliefs(predictor: PosePredictor, X_map: np.ndarray, states: np.ndarray,
                           weights: np.ndarray, camera: Camera, n_poses: int,
                           n_per_pose: int, mirror: bool, rng: np.random.Generator,
                           joint: np.ndarray | None = None) -> np.ndarray:
    """3D proposals of one frame: samples of p(Y | X) with X from the 2D beliefs (§5).

    The 2D poses are the most likely one and ``n_poses - 1`` draws: of the 2D stage's
    whole-pose draws ``joint`` when given (parts that fit together), else of each
    part's belief on its own; with ``mirror`` each also in its left/right-exchanged
    reading (a silhouette hardly tells which limb is the near one: the tracker's image
    likelihood and temporal continuity choose).

    Parameters
    ----------
    X_map : ndarray of shape (10, 5)
    states : ndarray of shape (10, N, 5)
    weights : ndarray of shape (10, N)
    joint : ndarray of shape (S, 10, 5), optional

    Returns
    -------
    ndarray of shape (n_poses * (1 + mirror) * n_per_pose, 47), world poses
    """
    if joint is not None and len(joint) and n_poses > 1:
        draws = joint[rng.choice(len(joint), size=n_poses - 1, replace=len(joint) < n_poses - 1)]
    else:
        draws = draw_2d_poses(states, weights, n_poses - 1, rng)
    X = np.concatenate([X_map[None], draws])
    if mirror:
        X = np.concatenate([X, X[:, list(PART_MIRROR)]])
    return predictor.sample(X, camera, n_per_pose, rng).reshape(-1, Y_DIM)
