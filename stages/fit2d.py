"""Refining 3D proposals against the 2D body: a Levenberg-Marquardt fit of the
pose Y to the 2D part endpoints, with the MoE's estimate as a Gaussian prior.

With known limb lengths, the 2D projection fixes each limb's 3D direction up to
the sign of its depth (Taylor 2000, the paper's ref. [26]); the MoE supplies that
sign and the unobservable twists, the 2D evidence the rest:

    E(delta) = sum_j || pi(P_j(Y0 (+) delta)) - x_j ||^2 / sigma_px^2
             + || delta / sigma_prior ||^2

where Y0 (+) delta turns each joint quaternion by a rotation vector in its local
frame (1-DOF knees and elbows only about z) and moves the root. Every frame is
solved at once: the Jacobian by forward differences over a batch of poses, the
normal equations as a batch of small linear systems.
"""
from __future__ import annotations

import numpy as np

from .body import quaternion as quat
from .body.camera import Camera
from .body.skeleton import GAMMA, JOINTS, PART_POINT_INDEX, XI, forward_kinematics, theta_slice

HINGES = ("right_knee", "right_elbow", "left_knee", "left_elbow")
# (slice of Y, number of tangent dimensions) for each block of delta
_BLOCKS = [("xi", XI, 3), ("gamma", GAMMA, 3)] + [
    (j, theta_slice(j), 1 if j in HINGES else 3) for j in JOINTS]
N_DOF = sum(b[2] for b in _BLOCKS)      # 28
N_POINTS = 16                           # the 15 markers and the head top


def _tangent_layout() -> tuple[np.ndarray, np.ndarray]:
    """For the 25 rotational columns of delta, which of Y's 11 quaternions (Gamma, then
    the joints) and which local axis each turns (hinges: z only)."""
    quat_index, axis_index = [], []
    for q, (name, _, n) in enumerate(_BLOCKS[1:]):
        axes = [0, 1, 2] if n == 3 else [2]
        quat_index += [q] * len(axes)
        axis_index += axes
    return np.array(quat_index), np.array(axis_index)


_QUAT_INDEX, _AXIS_INDEX = _tangent_layout()


def apply_delta(Y0: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Y0 (+) delta: poses (N, 47) moved by tangent vectors (N, 28): the root moved by
    delta[:, :3], each quaternion q turned in its local frame, q * exp(rv / 2)."""
    N = len(Y0)
    Y = np.empty_like(Y0, dtype=float)
    Y[:, XI] = Y0[:, XI] + delta[:, :3]
    rv = np.zeros((N, 11, 3))
    rv[:, _QUAT_INDEX, _AXIS_INDEX] = delta[:, 3:]
    q = quat.multiply(Y0[:, 3:].reshape(N, 11, 4), quat.from_rotvec(rv))
    Y[:, 3:] = q.reshape(N, 44)
    return Y


def observed_points(ends: np.ndarray) -> np.ndarray:
    """The 16 body points' 2D positions (N, 16, 2) from part endpoints (N, 10, 2, 2).

    Points shared by two parts (thorax, elbows, knees) are averaged; NaN parts are
    ignored.
    """
    N = ends.shape[0]
    total = np.zeros((N, N_POINTS, 2))
    count = np.zeros((N, N_POINTS, 1))
    flat_idx = PART_POINT_INDEX.reshape(-1)
    flat = ends.reshape(N, -1, 2)
    ok = np.all(np.isfinite(flat), axis=-1, keepdims=True)
    np.add.at(total, (slice(None), flat_idx), np.where(ok, flat, 0.0))
    np.add.at(count, (slice(None), flat_idx), ok.astype(float))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / count, np.nan)


def prior_sigmas(sigma_xi: float = 0.3, sigma_rot: float = 0.35) -> np.ndarray:
    """Prior standard deviations (28,): metres for the root, radians for rotations."""
    return np.concatenate([np.full(n, sigma_xi if name == "xi" else sigma_rot)
                           for name, _, n in _BLOCKS])


def refine_to_2d(Y0: np.ndarray, ends: np.ndarray, camera: Camera, sigma_px: float = 2.0,
                 sigma_prior: np.ndarray | None = None, n_iter: int = 15,
                 eps: float = 1e-5) -> np.ndarray:
    """Fit poses to observed 2D part endpoints, starting from and pulled toward Y0.

    Parameters
    ----------
    Y0 : ndarray of shape (N, 47)
        Initial poses and prior means (the MoE's estimate), world frame.
    ends : ndarray of shape (N, 10, 2, 2)
        Observed part axis endpoints in ``camera``'s pixels (NaN where unknown).
    sigma_px : float
        Standard deviation of the 2D endpoints, pixels.
    sigma_prior : ndarray of shape (28,), default :func:`prior_sigmas`
    n_iter : int
        Levenberg-Marquardt iterations.

    Returns
    -------
    ndarray of shape (N, 47)
    """
    obs = observed_points(ends)

    def residuals(Y: np.ndarray, rows: np.ndarray) -> np.ndarray:
        pts = forward_kinematics(Y).points                          # (n, 16, 3)
        r2d = (camera.project(pts) - obs[rows]) / sigma_px
        return np.nan_to_num(r2d, nan=0.0).reshape(len(Y), -1)

    return refine(Y0, residuals, sigma_prior, n_iter, eps)


def refine(Y0: np.ndarray, residuals, sigma_prior: np.ndarray | None = None,
           n_iter: int = 15, eps: float = 1e-5, jacobian=None) -> np.ndarray:
    """Levenberg-Marquardt on E(delta) = ||r(Y0 (+) delta)||^2 + ||delta / sigma_prior||^2.

    Parameters
    ----------
    Y0 : ndarray of shape (N, 47)
        Initial poses and prior means.
    residuals : callable
        ``residuals(Y (n, 47), rows (n,)) -> (n, R)``: the data residuals of poses Y,
        where ``rows`` tells which of the N problems each pose belongs to.
    sigma_prior : ndarray of shape (28,), default :func:`prior_sigmas`
    n_iter : int
    eps : float
        Forward-difference step.
    jacobian : callable, optional
        ``jacobian(Y (n, 47), Y_steps (n, 28, 47), eps, rows (n,)) -> (n, 28, R)``: the
        data residuals' derivatives along the 28 tangent directions, given the poses
        moved ``eps`` along each; default: forward differences of ``residuals``.

    Returns
    -------
    ndarray of shape (N, 47)
    """
    Y0 = np.asarray(Y0, float)
    sigma_prior = prior_sigmas() if sigma_prior is None else sigma_prior
    N = len(Y0)
    rows = np.arange(N)

    def res(Yb, delta, rws):
        return np.concatenate([residuals(apply_delta(Yb, delta), rws),
                               delta / sigma_prior], axis=1)

    delta = np.zeros((N, N_DOF))
    mu = np.full(N, 1e-2)
    r = res(Y0, delta, rows)
    cost = np.sum(r * r, axis=1)
    for _ in range(n_iter):
        steps = np.repeat(delta[:, None], N_DOF, axis=1) + eps * np.eye(N_DOF)[None]
        if jacobian is None:
            # forward differences of all problems in one batch of N * 28 poses
            rb = res(np.repeat(Y0, N_DOF, axis=0), steps.reshape(-1, N_DOF),
                     np.repeat(rows, N_DOF))
            J = (rb.reshape(N, N_DOF, -1) - r[:, None]) / eps        # (N, 28, R)
        else:       # the data residuals' given Jacobian; the prior's is diag(1 / sigma)
            Y_steps = apply_delta(np.repeat(Y0, N_DOF, axis=0), steps.reshape(-1, N_DOF))
            J_data = jacobian(apply_delta(Y0, delta), Y_steps.reshape(N, N_DOF, -1), eps,
                              rows)
            J_prior = np.broadcast_to(np.diag(1.0 / sigma_prior), (N, N_DOF, N_DOF))
            J = np.concatenate([J_data, J_prior], axis=2)
        JtJ = J @ J.transpose(0, 2, 1)                                  # (N, 28, 28)
        Jtr = (J @ r[..., None])[..., 0]                                # (N, 28)
        damp = mu[:, None, None] * (np.eye(N_DOF) * np.diagonal(JtJ, axis1=1, axis2=2)[:, None]
                                    + 1e-9 * np.eye(N_DOF))
        step = -np.linalg.solve(JtJ + damp, Jtr[..., None])[..., 0]
        cand = delta + step
        r_new = res(Y0, cand, rows)
        cost_new = np.sum(r_new * r_new, axis=1)
        better = cost_new < cost
        delta = np.where(better[:, None], cand, delta)
        r = np.where(better[:, None], r_new, r)
        cost = np.where(better, cost_new, cost)
        mu = np.where(better, mu * 0.3, mu * 10.0)
    Y = apply_delta(Y0, delta)
    Y[:, 3:] = quat.align_signs(Y[:, 3:].reshape(N, 11, 4)).reshape(N, 44)
    return Y


def refine_to_image(Y0: np.ndarray, camera: Camera, feats, config, sigma_px: float = 1.0,
                    n_iter: int = 10, sigma_prior: np.ndarray | None = None,
                    prior_residuals=None) -> np.ndarray:
    """Fit poses of one frame to its image: least squares on the Chamfer residuals of
    :func:`stages.chamfer.chamfer_residuals` (silhouette, coverage, visible edges),
    pulled toward Y0 by the prior, and optionally by a pose prior's residuals r_p:

        E(delta) = ||r_chamfer||^2 / sigma_px^2 + ||r_p(Y)||^2 + ||delta / sigma_prior||^2

    (e.g. :func:`stages.track3d.stance_residuals`: feet on the ground, pelvis over the
    feet, which fix the depth along the viewing ray that the silhouette hardly does).

    Parameters
    ----------
    Y0 : ndarray of shape (N, 47)
        Starting poses and prior means (e.g. the tracked pose), world frame.
    feats : stages.chamfer.ChamferFeatures
        The frame's distance maps (or a :class:`stages.chamfer.FrameRows`: each pose
        against its own frame, :func:`refine_frames`).
    config : stages.chamfer.ChamferConfig
    sigma_px : float
        Residuals are divided by it (pixels).
    prior_residuals : callable ``r_p(Y (n, 47), points=(n, 16, 3)) -> (n, R)``, or None
        Given Y's forward-kinematics points too (computed once for both terms).

    Returns
    -------
    ndarray of shape (N, 47)
    """
    from .chamfer import (PointDistances, chamfer_jacobian, chamfer_residuals,
                          residual_distances)

    # The Jacobian is taken at the accepted poses, which the fit has scored already:
    # the newest scored batch (a step accepted) or the pose accepted before (a step
    # refused), so their distances are kept rather than computed again
    scored: dict = {}

    def residuals(Y: np.ndarray, rows: np.ndarray) -> np.ndarray:
        pts = forward_kinematics(Y).points
        d = residual_distances(Y, camera, feats, config, pts)
        scored["newest"] = (Y, d)
        r = chamfer_residuals(Y, camera, feats, config, distances=d) / sigma_px
        if prior_residuals is None:
            return r
        return np.concatenate([r, prior_residuals(Y, points=pts)], axis=1)

    def known_distances(Y: np.ndarray) -> PointDistances | None:
        # Y's distances row by row from the two kept batches (a pose in both has the
        # same distances in both), or None if a row is in neither
        d, found = None, np.zeros(len(Y), bool)
        for Yk, dk in (scored[k] for k in ("accepted", "newest") if k in scored):
            same = np.all(Yk == Y, axis=1)
            d = dk if d is None else dk.where(same, d)
            found |= same
        return d if found.all() else None

    def jacobian(Y: np.ndarray, Y_steps: np.ndarray, eps: float, rows: np.ndarray
                 ) -> np.ndarray:
        # the Chamfer part by the chain rule through the projected parts; the pose
        # prior's few residuals by forward differences; the stepped poses' forward
        # kinematics once for both
        n, D = Y_steps.shape[:2]
        flat = Y_steps.reshape(n * D, -1)
        pts, pts_s = forward_kinematics(Y).points, forward_kinematics(flat).points
        d = known_distances(Y)
        if d is None:
            d = residual_distances(Y, camera, feats, config, pts)
        scored["accepted"] = (Y, d)
        J = chamfer_jacobian(Y, Y_steps, eps, camera, feats, config, points=pts,
                             points_steps=pts_s, distances=d) / sigma_px
        if prior_residuals is None:
            return J
        rp = prior_residuals(Y, points=pts)
        Jp = (prior_residuals(flat, points=pts_s).reshape(n, D, -1) - rp[:, None]) / eps
        return np.concatenate([J, Jp], axis=2)

    return refine(Y0, residuals, sigma_prior, n_iter, jacobian=jacobian)


def refine_frames(Y0: np.ndarray, camera: Camera, frames: list, config, sigma_px: float = 1.0,
                  n_iter: int = 10, sigma_prior: np.ndarray | None = None,
                  prior_residuals=None) -> np.ndarray:
    """:func:`refine_to_image` of the candidates of several frames, each against its own
    frame, in as few batches as possible: one per number of foreground samples (a
    frame with fewer foreground pixels than ``config.coverage_points`` has fewer
    coverage residuals). The problems are independent, so the result is each frame's
    :func:`refine_to_image`; the batch only shares numpy's per-call cost (most of a
    small fit's time) between the frames.

    Parameters
    ----------
    Y0 : ndarray of shape (n, K, 47)
        K starting poses (and prior means) for each of n frames.
    frames : n stages.chamfer.ChamferFeatures

    Returns
    -------
    ndarray of shape (n, K, 47)
    """
    from .chamfer import frame_rows

    Y0 = np.asarray(Y0, float)
    n, K = Y0.shape[:2]
    out = np.empty_like(Y0)
    sizes = np.array([len(f.fg_points) for f in frames])
    for size in np.unique(sizes):
        idx = np.flatnonzero(sizes == size)
        rows = frame_rows([frames[i] for i in idx], [K] * len(idx))
        fitted = refine_to_image(Y0[idx].reshape(-1, Y0.shape[-1]), camera, rows, config,
                                 sigma_px, n_iter, sigma_prior, prior_residuals)
        out[idx] = fitted.reshape(len(idx), K, -1)
    return out
