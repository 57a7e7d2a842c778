"""Tracking in 3D (paper §6, Fig. 3(d)): a hidden Markov model over the video's 3D poses,
solved with the same non-parametric belief propagation as the 2D body (:mod:`stages.nbp`).

The chain Y_1 - Y_2 - ... - Y_T carries temporal potentials

    psi^T(Y_t, Y_t+1) = N(Y_t+1 - Y_t; 0, Sigma_T),

Sigma_T diagonal, learned from the train clips' frame-to-frame changes and scaled to
the video's frame rate. Each frame's MoE samples of p(Y | X) (drawn with X from the
2D beliefs) form its proposal distribution, its likelihood is the Chamfer likelihood
of :mod:`stages.chamfer`, and messages are passed forward, then backward over the
whole batch, so every belief is a smoothed marginal

    b_t(Y_t) ∝ phi(I_t | Y_t) m_{t-1 -> t}(Y_t) m_{t+1 -> t}(Y_t).

Particle smoothing depends on its random draws (each belief collapses onto few
particles), so several runs are made and :func:`combine_runs` takes, by Viterbi, the
path through their per-frame poses that explains the images best without jumping.

The state is the pose vector Y (47) itself; each frame's quaternions are put on the
hemisphere of a reference sequence that is continuous in time, so nearby poses are
nearby vectors and the Gaussian kernels are meaningful.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.special import log_ndtr

from . import nbp, nbp2d
from .body import quaternion as quat
from .body.skeleton import (GAMMA, MARKER_INDEX, THETA, Y_DIM, forward_kinematics,
                            lowest_ankle, mirrored_joints)

N_QUATS = (Y_DIM - 3) // 4          # Gamma and the 10 joints


@dataclass(frozen=True)
class TrackConfig:
    """Settings of ``monopose track``."""

    n_particles: int = 100
    temporal_scale: float = 1.0     # Sigma_T's standard deviations times this
    proposal_bandwidth: float = 0.5 # MoE-sample kernel, in units of the temporal std
    min_std: float = 0.002          # floor of every temporal standard deviation
    estimate: str = "mean"          # the reported pose: belief "mean" or "map"
    # the stance prior (chosen on the train renders): the lower ankle at its standing
    # height within ground_sigma_m, the pelvis over the ankles' midpoint within balance_m
    ground_sigma_m: float = 0.02    # (0: off)
    balance_m: float = 0.15         # (0: off; train clips: rms 0.07 walking, 0.14 dancing)
    # ... and the lower ankle off the ground (a jump, an aerial) with this probability,
    # then above its standing height by a half-normal of scale (rms) ground_air_sigma_m
    # (0: the feet always on the ground, as both action configs keep them: dancing.toml
    # gives the evidence)
    ground_air_weight: float = 0.0
    ground_air_sigma_m: float = 0.3
    restarts: int = 8               # independent runs, combined by combine_runs
    moe_candidate: bool = True      # the per-frame MoE expected pose, fitted, joins them
    motion_m_per_s: float = 12.0    # combine_runs' tolerance of a marker's jump between
                                    # frames (sigma = this / fps; chosen on the train
                                    # renders from 3, 6, 12 and 30 m/s)
    heading: bool = True            # the facing-follows-motion prior and the depth-mirrored
                                    # candidates in the combination (see Heading)
    heading_depth_noise: float = 0.1  # the track's velocity noise along the viewing ray
                                    # (m/s; train renders: rms 0.04-0.10)
    mirror_refine_iter: int = 3     # LM iterations fitting each mirrored candidate
    reading_edge_weight: float = 10.0  # that combination also takes each candidate's
                                    # visible-outline edge distance (px, chamfer
                                    # edge_term) times this off its score: a pose and its
                                    # depth mirror draw their limbs in the opposite depth
                                    # order, and only the right one's visible outline
                                    # lies on the image edges (0: off; 14 walking train
                                    # renders, track only, seeds 0 / 1: 699.0 / 713.4 mm
                                    # summed at 0, 677.9 / 683.9 at 10, 686.2 / 706.2 at
                                    # 30; four dance train renders 1232.6 -> 1117.6 at 10)
    limb_exchanges: bool = False    # the limb exchange of every candidate (limb_exchange)
                                    # joins the depth mirrors in the combination (off: on
                                    # the 15 walking train renders, track only, 926.0 ->
                                    # 916.8 / 937.1 -> 937.4 mm summed at seeds 0 / 1,
                                    # the side views better, 42.8 -> 37.8 and 78.7 ->
                                    # 67.7 at seed 0, the distractor 124.4 -> 140.7, 3-12%
                                    # more time; four dance renders 1475.7 -> 1617.1 mm)
    smooth_s: float = 0.1           # the reported track's Gaussian smoothing over time (s;
                                    # 0: off; chosen on the train renders)
    reseat_sweeps: int = 2          # the combined track's limbs re-seated on the images
                                    # from the model's limb library, sweeps over the four
                                    # limbs (stages.limbs3d; 0: off), before smoothing
    rounds: int = 2                 # rounds of re-seating, smoothing, refit, smoothing
                                    # (chosen on the train renders from 1, 2, 3)
    fit_width: bool = True          # measure the person's width (the radius scale of the
                                    # body's cylinders, stages.body_width) at the combined
                                    # track, and track again with it (False: keep
                                    # chamfer.radius_scale; chosen on the train renders)
    width_tolerance: float = 0.05   # ... only when the measured width differs from
                                    # chamfer.radius_scale by more than this fraction (a
                                    # 5% wider body is tracked ~0.7% too near, within the
                                    # runs' spread; a second track doubles the time)
    width_settle: float = 0.02      # once a width pass has run, passes go on until the
                                    # width measured moves less than this fraction (a
                                    # track too narrow comes a little too near and
                                    # measures the person a little narrower: 1.27 at
                                    # first, 1.32 the next time for a body 30% broader)
    width_passes: int = 4           # at most this many width measurements, each of the
                                    # track made with the width measured before
    width_resmooth: bool = True     # a track with the measured width runs the chain
                                    # smoother again (False: only the fit to the images
                                    # and the combination of the same runs again)
    label_sigma_px: float = 10.0    # labelled frames (nbp2d --labels, kept in nbp2d.h5):
                                    # the candidates' projected markers scored against
                                    # them by a Gaussian of this spread (px) in the
                                    # combination (label_log_prior)
    refit_root_m: float = 0.3       # the smoothed track fitted to the images once more,
                                    # root prior std (m) around it, and smoothed again
                                    # (0: off; chosen on the train renders; walking.toml
                                    # turns it off, dancing keeps it)
    outlier_weight: float = 0.0     # weight of psi^T's broad component (0: the paper's)
    outlier_scale: float = 10.0     # its standard deviations, in units of Sigma_T's
    refine_iter: int = 6            # LM iterations fitting each tracked pose to its image
                                    # (15 walking train renders: 6 and the former 10 give
                                    # 955.6 and 953.0 mm summed; 6 tracks 9% faster,
                                    # timed back to back)
    refine_sigma_px: float = 1.0    # the image residuals' scale in that fit
    refine_root_m: float = 1.0      # that fit's prior std (m) of the root around the track
    seed: int = 0


# ------------------------------------------------------------------ quaternions
def quaternion_view(Y: np.ndarray) -> np.ndarray:
    """The 11 quaternions (Gamma, 10 joints) of poses (..., 47) as (..., 11, 4)."""
    return Y[..., 3:].reshape(*Y.shape[:-1], N_QUATS, 4)


def continuous_reference(Y: np.ndarray) -> np.ndarray:
    """Poses (T, 47) with each quaternion's sign chosen to follow the previous frame."""
    Y = np.array(Y, float)
    q = quaternion_view(Y)
    q[0] = quat.align_signs(q[0])
    for t in range(1, len(Y)):
        q[t] = quat.align_signs(q[t], q[t - 1])
    Y[:, 3:] = q.reshape(len(Y), -1)
    return Y


def align_to(Y: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Poses (..., S, 47) with quaternion signs on the hemisphere of ``reference`` (..., 47)."""
    Y = np.array(Y, float)
    q = quaternion_view(Y)
    ref = quaternion_view(reference)[..., None, :, :]
    q *= np.where(np.sum(q * ref, axis=-1, keepdims=True) < 0, -1.0, 1.0)
    return Y


def normalise_pose(Y: np.ndarray) -> np.ndarray:
    """Poses with unit quaternions (w >= 0)."""
    Y = np.array(Y, float)
    q = quat.align_signs(quat.normalise(quaternion_view(Y)))
    Y[..., 3:] = q.reshape(*Y.shape[:-1], -1)
    return Y


# ------------------------------------------------------------------ dynamics
def temporal_rates(clips: Sequence[np.ndarray], fps: Sequence[float]) -> np.ndarray:
    """Root-mean-square rate of change per second of every pose coordinate.

    Parameters
    ----------
    clips : sequence of ndarray of shape (T_k, 47)
        Training clips (quaternion signs are made continuous first).
    fps : sequence of float

    Returns
    -------
    ndarray of shape (47,): sqrt(mean((Y_t+1 - Y_t)^2)) * fps
    """
    sq, n = np.zeros(Y_DIM), 0
    for Y, f in zip(clips, fps):
        if len(Y) < 2:
            continue
        d = np.diff(continuous_reference(Y), axis=0) * f
        sq += np.sum(d * d, axis=0)
        n += len(d)
    if n == 0:
        raise ValueError("temporal_rates: no clip has two frames")
    return np.sqrt(sq / n)


def temporal_std(rates: np.ndarray, fps: float, config: TrackConfig) -> np.ndarray:
    """Sigma_T's standard deviations (47,) at the video's frame rate."""
    return np.maximum(rates / fps * config.temporal_scale, config.min_std)


@dataclass(frozen=True)
class TemporalGaussian:
    """psi^T(Y_t+1 | Y_t) = (1 - eps) N(Y_t+1; Y_t, diag(std^2))
    + eps N(Y_t+1; Y_t, diag((kappa std)^2)), symmetric in time.

    With eps = 0 it is the paper's N(0, Sigma_T). A small broad component (eps > 0)
    lets the chain leave a wrong mode: a frame whose proposals explain the image far
    better than anything near its neighbours' beliefs is not vetoed by them.
    """

    std: np.ndarray
    outlier_weight: float = 0.0
    outlier_scale: float = 10.0

    def _log_normal(self, x_from: np.ndarray, x_to: np.ndarray, std: np.ndarray) -> np.ndarray:
        a, b = x_from / std, x_to / std
        sq = np.sum(a * a, 1)[:, None] + np.sum(b * b, 1)[None] - 2.0 * a @ b.T
        return -0.5 * np.maximum(sq, 0.0) - np.sum(np.log(std)) \
            - 0.5 * len(std) * np.log(2 * np.pi)

    def log_density(self, x_from: np.ndarray, x_to: np.ndarray) -> np.ndarray:
        """log psi(x_to[m] | x_from[n]), shape (n, m)."""
        core = self._log_normal(x_from, x_to, self.std)
        if self.outlier_weight <= 0:
            return core
        broad = self._log_normal(x_from, x_to, self.std * self.outlier_scale)
        return np.logaddexp(np.log1p(-self.outlier_weight) + core,
                            np.log(self.outlier_weight) + broad)

    def sample(self, x_from: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        if self.outlier_weight <= 0:
            return x_from + rng.standard_normal(x_from.shape) * self.std
        scale = np.where(rng.random(len(x_from)) < self.outlier_weight,
                         self.outlier_scale, 1.0)[:, None]
        return x_from + rng.standard_normal(x_from.shape) * self.std * scale


@dataclass(frozen=True)
class Stance:
    """How a person stands on the world ground plane y = 0 (FORMATS.md), learned from
    the train clips: the lower ankle at ``height`` (m) give or take ``ground_sigma``,
    the pelvis above the ankles' midpoint up to a horizontal offset of ``balance``
    (m, rms). A term whose sigma is 0 is left out. With ``air_weight`` > 0 the lower
    ankle is off the ground with that probability, above ``height`` by a half-normal of
    scale (rms) ``air_sigma`` (m): :func:`ground_residual`."""

    height: float
    ground_sigma: float
    balance: float
    air_weight: float = 0.0
    air_sigma: float = 0.3


def ground_residual(h: np.ndarray, stance: Stance) -> np.ndarray:
    """The whitened residual r (N,) of the lower ankle's heights h (N,) (m), with
    -r^2 / 2 = log p(h) up to a constant.

    On the ground only (``air_weight`` 0): r = (h - h0) / sigma_g. With the person off
    the ground with probability w, a height a >= 0 above it half-normal of scale (rms)
    sigma_a
    and seen, like the standing height, within sigma_g:

        p(h) = (1 - w) N(h; h0, sigma_g) + w (2 / s) phi(u) Phi(alpha u),
        u = (h - h0) / s,  s^2 = sigma_a^2 + sigma_g^2,  alpha = sigma_a / sigma_g

    (the air term is the skew-normal law of a + noise, smooth in h), and
    r = sqrt(2 (log p_max - log p(h))) with p_max = (1 - w) phi(0) / sigma_g +
    2 w phi(0) / s, which bounds p from above (r is real and smooth; far above the
    ground it grows like (h - h0) / s, so an airborne pose pays about
    -log 2w + log(s / sigma_g) + u^2 / 2, ~10 nats 1 m up at the dancing settings, rather
    than a ground term that pulls its feet to the floor). r has no sign and is not 0 at
    its minimum (r_min ~ 0.05 at the dancing settings), so dr/dh is 0 there: a
    least-squares fit (:func:`stages.fit2d.refine`) weighs the term little within about a
    millimetre of the mode and may stop there, a sub-millimetre effect.
    """
    z = (h - stance.height) / stance.ground_sigma
    w = stance.air_weight
    if w <= 0:
        return z
    s = np.hypot(stance.air_sigma, stance.ground_sigma)
    u = (h - stance.height) / s
    log_ground = np.log1p(-w) - np.log(stance.ground_sigma) - 0.5 * z * z
    log_air = (np.log(2 * w) - np.log(s) - 0.5 * u * u
               + log_ndtr(stance.air_sigma / stance.ground_sigma * u))
    log_max = np.logaddexp(np.log1p(-w) - np.log(stance.ground_sigma), np.log(2 * w / s))
    return np.sqrt(np.maximum(2 * (log_max - np.logaddexp(log_ground, log_air)), 0.0))


def stance_residuals(Y: np.ndarray, stance: Stance, points: np.ndarray | None = None
                     ) -> np.ndarray:
    """Whitened stance residuals (N, R <= 3) of poses (N, 47):

        r = [(h_low - h) / sigma_g, (pelvis - ankle midpoint)_{x,z} / sigma_b]

    (the first as :func:`ground_residual`, which allows for the feet off the ground).

    A monocular silhouette hardly fixes the depth along the viewing ray; through the
    calibrated camera the ground contact and the balance over the feet do. ``points``:
    Y's forward-kinematics points (N, 16, 3), if at hand.
    """
    pts = forward_kinematics(Y).points if points is None else points
    r = []
    if stance.ground_sigma > 0:
        r.append(ground_residual(lowest_ankle(pts), stance)[:, None])
    if stance.balance > 0:
        ankles = pts[:, [MARKER_INDEX["left_ankle"], MARKER_INDEX["right_ankle"]]]
        r.append((pts[:, 0] - ankles.mean(axis=1))[:, [0, 2]] / stance.balance)
    return np.concatenate(r, axis=1) if r else np.zeros((len(Y), 0))


def stance_log_prior(Y: np.ndarray, stance: Stance, points: np.ndarray | None = None
                     ) -> np.ndarray:
    """log p(stance | Y) = -||r||^2 / 2 (up to a constant), shape (N,); ``points`` as
    for :func:`stance_residuals`."""
    r = stance_residuals(Y, stance, points)
    return -0.5 * np.sum(r * r, axis=1)


# ------------------------------------------------------------------ heading
#: The time scale (s) over which the pelvis velocity is measured, in training and in
#: tracking alike (a Gaussian derivative of this standard deviation).
HEADING_SMOOTH_S = 0.5


def facing(Y: np.ndarray) -> np.ndarray:
    """The body's horizontal facing direction, unit vectors (..., 2) in the world (x, z)
    plane: the root's local +x axis (the way the feet point) rotated by Gamma."""
    fwd = quat.to_matrix(Y[..., GAMMA])[..., [0, 2], 0]
    return fwd / np.maximum(np.linalg.norm(fwd, axis=-1, keepdims=True), 1e-9)


def _end_anchor(x: np.ndarray, m: int) -> np.ndarray:
    """The value at index 0 (D,) of a straight line fitted to x[:m] (m >= 2)."""
    i = np.arange(m, dtype=float)
    A = np.stack([np.ones(m), i], axis=1)
    return np.linalg.lstsq(A, x[:m], rcond=None)[0][0]


def _smooth(x: np.ndarray, sigma: float) -> np.ndarray:
    """A Gaussian filter along axis 0 of x (T, D), the ends padded by point reflection
    (2 a - x_k, repeated as often as the kernel needs) about an anchor a that is the
    end value of a straight line fitted to the first (last) 2 sigma + 1 frames: a
    steady motion stays steady there, and the end frames are smoothed too (less than
    the others: an end value is an extrapolation)."""
    T = len(x)
    if T < 2:
        return np.array(x, float)
    n = int(4 * sigma) + 1
    padded = np.pad(np.asarray(x, float), ((n, n), (0, 0)), mode="reflect", reflect_type="odd")
    m = min(T, max(2, int(2 * sigma) + 1))
    padded[:n] += 2 * (_end_anchor(x, m) - x[0])
    padded[-n:] += 2 * (_end_anchor(x[::-1], m) - x[-1])
    return gaussian_filter1d(padded, sigma, axis=0, mode="nearest")[n:-n]


def _rate(x: np.ndarray, sigma: float) -> np.ndarray:
    """The rate of change per frame (T, D) of x (T, D), smoothed by a Gaussian of
    sigma frames (exact for a steady motion)."""
    if len(x) < 2:
        return np.zeros_like(x)
    return np.gradient(_smooth(x, sigma), axis=0)


def pelvis_velocity(pelvis: np.ndarray, fps: float) -> np.ndarray:
    """Horizontal pelvis velocity (T, 2) in m/s from world positions (T, 3), measured
    over a Gaussian of ``HEADING_SMOOTH_S`` seconds."""
    return _rate(pelvis[:, [0, 2]], HEADING_SMOOTH_S * fps) * fps


@dataclass(frozen=True)
class Heading:
    """How an action's body moves relative to the way it faces, learned from the train
    clips: the horizontal pelvis velocity is

        v = s f + e,  e ~ N(0, sigma^2 I_2)

    with f the unit facing direction, s the mean forward speed (m/s) and sigma the
    spread (m/s). Walkers move the way they face (train clips: s = 0.90, sigma = 0.17);
    dancers hardly (0.34, 0.45), and the prior fades by itself.

    It is what tells a pose from its depth mirror (:func:`depth_mirror`): the two
    project alike, but face opposite ways along the viewing ray.
    """

    speed: float
    sigma: float

    def log_prior(self, Y: np.ndarray, velocity: np.ndarray, ray: np.ndarray,
                  depth_noise: float, noise: float) -> np.ndarray:
        """log p(v | f(Y)) up to a term free of Y, with the measured velocity's own
        noise added: along the viewing ray (a monocular track's depth wanders) and
        across it,

            log N(v; s f, Sigma_t),  Sigma_t = sigma^2 I + depth_noise^2 r r^T
                                               + noise^2 (I - r r^T)
            = s f^T Sigma_t^-1 v - s^2 f^T Sigma_t^-1 f / 2 + const.

        Parameters
        ----------
        Y : ndarray of shape (T, K, 47)    candidate poses
        velocity : ndarray of shape (T, 2) the track's measured pelvis velocity (m/s)
        ray : ndarray of shape (T, 2)      horizontal unit viewing ray at the pelvis
        depth_noise, noise : float         the velocity's noise along / across it (m/s)
        """
        f = facing(Y)                                                   # (T, K, 2)
        across = np.stack([-ray[:, 1], ray[:, 0]], axis=1)
        inv_along = 1.0 / (self.sigma ** 2 + depth_noise ** 2)
        inv_across = 1.0 / (self.sigma ** 2 + noise ** 2)
        f_al, f_ac = np.einsum("tkc,tc->tk", f, ray), np.einsum("tkc,tc->tk", f, across)
        v_al, v_ac = np.sum(velocity * ray, 1)[:, None], np.sum(velocity * across, 1)[:, None]
        s = self.speed
        return (s * (f_al * v_al * inv_along + f_ac * v_ac * inv_across)
                - 0.5 * s * s * (f_al ** 2 * inv_along + f_ac ** 2 * inv_across))


def horizontal_rays(points: np.ndarray, camera_centre: np.ndarray) -> np.ndarray:
    """Unit horizontal (world x, z) directions (T, 2) from the camera to points (T, 3)."""
    ray = (np.asarray(points, float) - camera_centre)[:, [0, 2]]
    return ray / np.maximum(np.linalg.norm(ray, axis=1, keepdims=True), 1e-9)


def track_heading_prior(heading: "Heading", Y: np.ndarray, pelvis: np.ndarray,
                        camera_centre: np.ndarray, fps: float,
                        depth_noise: float) -> np.ndarray:
    """:meth:`Heading.log_prior` (T, K) of candidate poses Y (T, K, 47) against the
    velocity of a track's pelvis (T, 3): measured over ``HEADING_SMOOTH_S``, its
    noise ``depth_noise`` along the viewing rays and :func:`velocity_noise` across."""
    ray = horizontal_rays(pelvis, camera_centre)
    return heading.log_prior(Y, pelvis_velocity(pelvis, fps), ray, depth_noise,
                             velocity_noise(pelvis, fps, ray))


def heading_model(clips: Sequence[np.ndarray], fps: Sequence[float]) -> Heading:
    """:class:`Heading` fitted to train clips (T_k, 47) by maximum likelihood:
    s = mean(f . v), sigma^2 = mean(|v - s f|^2) / 2."""
    f = np.concatenate([facing(Y) for Y in clips])
    v = np.concatenate([pelvis_velocity(Y[:, :3], r) for Y, r in zip(clips, fps)])
    s = float(np.mean(np.sum(f * v, axis=1)))
    sigma = float(np.sqrt(np.mean(np.sum((v - s * f) ** 2, axis=1)) / 2))
    return Heading(s, max(sigma, 1e-3))


def velocity_noise(pelvis: np.ndarray, fps: float, ray: np.ndarray | None = None) -> float:
    """The noise (m/s) of :func:`pelvis_velocity` on a tracked trajectory (T, 3): the
    residual about the smoothed trajectory taken as white noise per frame, passed
    through the same Gaussian derivative. With ``ray`` (T, 2), the horizontal unit
    viewing rays, only the residual across them (the depth along them wanders more
    slowly than white noise and has its own term); otherwise per world axis."""
    sigma = HEADING_SMOOTH_S * fps
    p = pelvis[:, [0, 2]]
    r = p - _smooth(p, sigma)
    if ray is not None:
        r = r[:, 0] * -ray[:, 1] + r[:, 1] * ray[:, 0]
    impulse = np.zeros((2 * int(8 * sigma) + 3, 1))
    impulse[len(impulse) // 2] = 1.0
    gain = np.sqrt(np.sum(_rate(impulse, sigma) ** 2)) * fps       # white noise's rate
    return float(np.sqrt(np.mean(r * r)) * gain)


def depth_mirror(Y: np.ndarray, camera_centre: np.ndarray) -> np.ndarray:
    """Poses (N, 47) reflected across the plane through their pelvis normal to the
    viewing ray, with left and right relabelled: valid poses that project almost as
    the originals (exactly under orthography) but face the other way along the ray.

    With n the ray's unit direction, M_n = I - 2 n n^T and M_z = diag(1, 1, -1) the
    skeleton's own left-right reflection, the root rotation becomes M_n Gamma M_z
    and each joint the reflection M_z theta M_z of its mirror joint (as in
    :func:`stages.body.skeleton.mirror_pose`); the pelvis stays.
    """
    Y = np.asarray(Y, float)
    n = Y[:, :3] - np.asarray(camera_centre, float)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    M_n = np.eye(3) - 2 * n[:, :, None] * n[:, None, :]
    out = limb_exchange(Y)                                   # the joints, then the root
    out[:, GAMMA] = quat.from_matrix(M_n @ quat.to_matrix(Y[:, GAMMA]) @ np.diag([1, 1, -1.0]))
    return out


def limb_exchange(Y: np.ndarray) -> np.ndarray:
    """Poses (N, 47) with the left and right limbs exchanged and the root kept: each
    joint takes its mirror joint's rotation reflected (:func:`depth_mirror` is this with
    the root reflected too), the body's position and orientation stay.

    A walker's limbs swing about its left-right axis, so the arm or leg forward and
    the one back project almost alike whichever side is forward: seen side-on, the near
    and far limbs cross the same silhouette; seen from the front, a limb swung toward
    the camera foreshortens as one swung away. The image fit settles what differs; the
    occlusion-aware edges, continuity and the labelled frames decide between the two.
    """
    Y = np.asarray(Y, float)
    out = Y.copy()
    out[:, THETA] = mirrored_joints(Y)
    return out


# ------------------------------------------------------------------ smoothing
def smooth_chain(proposals: Sequence[nbp.Proposal],
                 log_likelihood: Callable[[int, np.ndarray], np.ndarray],
                 temporal: nbp.Conditional, n_particles: int,
                 rng: np.random.Generator) -> nbp.PampasResult:
    """Forward-backward non-parametric BP on the chain 0 - 1 - ... - T-1.

    One forward sweep (t = 0..T-1) then one backward sweep (t = T-1..0) of PAMPAS
    updates: on a chain this is exact belief propagation (up to the particle
    approximation), so the final beliefs are the smoothed marginals.

    Parameters
    ----------
    proposals : one :class:`stages.nbp.Proposal` per frame
    log_likelihood : f(t, Y (n, D)) -> log phi(I_t | Y) (n,)
    temporal : the symmetric temporal conditional psi^T
    """
    T = len(proposals)
    edges = {}
    for t in range(T - 1):
        edges[(t, t + 1)] = temporal
        edges[(t + 1, t)] = temporal
    graph = nbp.Graph(T, edges)
    schedule = list(range(T)) + list(range(T - 2, -1, -1))
    return nbp.pampas(graph, proposals, lambda t, x, beliefs: log_likelihood(t, x),
                      n_particles=n_particles, n_iter=1, rng=rng, schedule=schedule)


def belief_mean(b: nbp.Particles) -> np.ndarray:
    """The weighted mean of a belief's particles (47,), quaternions renormalised."""
    return normalise_pose(b.weights @ b.x)


@dataclass
class TrackResult:
    """The tracked video.

    Attributes
    ----------
    pose : ndarray of shape (T, 47)      the reported pose per frame (world)
    particles : ndarray of shape (T, N, 47)
    weights : ndarray of shape (T, N)
    log_likelihood : ndarray of shape (T,) or None   log phi of the reported pose
        (None until the caller has scored the final poses)
    """

    pose: np.ndarray
    particles: np.ndarray
    weights: np.ndarray
    log_likelihood: np.ndarray | None = None


def chain_potentials(samples: np.ndarray, expected: np.ndarray, rates: np.ndarray,
                     fps: float, config: TrackConfig
                     ) -> tuple[list[nbp.Proposal], TemporalGaussian]:
    """The chain's proposal distributions and temporal potential.

    Parameters
    ----------
    samples : ndarray of shape (T, S, 47)
        Samples of p(Y_t | I_t) from the MoE (world), the proposal distributions.
    expected : ndarray of shape (T, 47)
        The per-frame expected poses; they set the quaternion hemispheres.
    rates : ndarray of shape (47,)
        :func:`temporal_rates` of the train clips.
    fps : float
        The video's frame rate.
    """
    S = align_to(samples, continuous_reference(expected))
    std = temporal_std(rates, fps, config)
    bw = std * config.proposal_bandwidth
    proposals = [nbp.Proposal(S[t], np.zeros(S.shape[1]), bw) for t in range(len(S))]
    return proposals, TemporalGaussian(std, config.outlier_weight, config.outlier_scale)


def smoothing_run(k: int, proposals: Sequence[nbp.Proposal], temporal: TemporalGaussian,
                  log_likelihood: Callable[[int, np.ndarray], np.ndarray],
                  config: TrackConfig) -> TrackResult:
    """Run k of the particle smoother over the video, with its own random stream.

    Particle smoothing depends on its random draws; ``config.restarts`` runs are made
    and :func:`combine_runs` makes one track of them.

    Parameters
    ----------
    log_likelihood : f(t, Y (n, 47)) -> (n,)

    Returns
    -------
    :class:`TrackResult` with the per-frame belief means (or MAP particles), not yet
    scored (the caller scores the poses it reports, after any fit to the images).
    """
    rng = np.random.default_rng(config.seed if k == 0 else [config.seed, k])
    res = smooth_chain(proposals, log_likelihood, temporal, config.n_particles, rng)
    if config.estimate == "map":
        pose = np.stack([normalise_pose(b.best()) for b in res.beliefs])
    else:
        pose = np.stack([belief_mean(b) for b in res.beliefs])
    return TrackResult(pose=pose, particles=np.stack([b.x for b in res.beliefs]),
                       weights=np.stack([b.weights for b in res.beliefs]))


def combine_runs(poses: np.ndarray, log_likelihood: np.ndarray,
                 motion_sigma_m: float) -> np.ndarray:
    """The most probable track through several runs' poses (Viterbi).

    At every frame one of the K runs' poses is taken; the path maximises

        sum_t log phi(I_t | Y_t) - sum_t ||M(Y_t) - M(Y_t-1)||^2 / (2 sigma^2)

    with M the 15 markers (m): each frame's best-explained pose, as long as the
    chain does not jump. Runs of a particle smoother go wrong in different frames
    (each belief collapses onto few particles), so a path through all of them is
    better than the best single run.

    Parameters
    ----------
    poses : ndarray of shape (T, K, 47)
    log_likelihood : ndarray of shape (T, K)
    motion_sigma_m : float
        Typical motion of a marker between consecutive frames (m).

    Returns
    -------
    ndarray of shape (T,): the chosen run per frame.
    """
    T, K = log_likelihood.shape
    M = forward_kinematics(poses.reshape(T * K, -1)).markers.reshape(T, K, -1)
    jump = np.sum((M[:-1, :, None] - M[1:, None]) ** 2, axis=-1)      # (T-1, K from, K to)
    return nbp.viterbi(log_likelihood, -jump / (2 * motion_sigma_m ** 2))


def label_log_prior(poses: np.ndarray, camera, frames: np.ndarray, labels: np.ndarray,
                    sigma_px: float) -> np.ndarray:
    """What a user's labelled frames (``--labels``) add to the candidates of
    :func:`combine_runs`: at each labelled frame t,

        - sum_m |pi(M_m(Y)) - l_m|^2 / (2 sigma_px^2)

    over its given markers m (pi the camera's projection), 0 at other frames: the
    candidate that projects onto the labels, left and right included, is taken there.

    Parameters
    ----------
    poses : ndarray of shape (T, K, 47)
    frames : ndarray of shape (L,), int
    labels : ndarray of shape (L, 15, 2), px, NaN where not given

    Returns
    -------
    ndarray of shape (T, K)
    """
    T, K = poses.shape[:2]
    px = np.zeros((T, K, len(MARKER_INDEX), 2))          # projected at labelled frames only
    if len(frames):
        m = forward_kinematics(poses[frames].reshape(len(frames) * K, -1)).markers
        px[frames] = camera.project(m).reshape(len(frames), K, -1, 2)
    return nbp2d.label_log_prior(px, frames, labels, sigma_px)   # the 2D stage's own


def smooth_track(Y: np.ndarray, fps: float, smooth_s: float) -> np.ndarray:
    """The reported poses (T, 47) smoothed over time by a Gaussian of ``smooth_s``
    seconds, coordinate by coordinate, the quaternions on a time-continuous hemisphere
    and renormalised.

    Each frame's pose is fitted to its own image and picked from several candidates,
    which leaves a jitter (in depth above all) far faster than a body moves; psi^T
    says as much. The ends are padded by point reflection, so a steady motion stays
    steady there.
    """
    if smooth_s <= 0 or len(Y) < 3:
        return np.asarray(Y, float)
    return normalise_pose(_smooth(continuous_reference(Y), smooth_s * fps))


def pick_path(runs: list[TrackResult], path: np.ndarray) -> TrackResult:
    """The track that takes run ``path[t]`` at frame t (frame by frame: the runs'
    particle sets are not stacked)."""
    def pick(name: str) -> np.ndarray:
        return np.stack([getattr(runs[k], name)[t] for t, k in enumerate(path)])
    return TrackResult(pose=pick("pose"), particles=pick("particles"),
                       weights=pick("weights"), log_likelihood=pick("log_likelihood"))
