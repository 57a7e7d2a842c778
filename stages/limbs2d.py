"""The 2D loose-limbed body model (paper §4.3, after Sigal & Black CVPR 2006).

For each of 8 discrete views V (the body's azimuth relative to the camera, in 45°
bins; 0 the person faces the camera, 2 the camera sees their right side, 4 their
back, 6 their left side) the model holds

- kinematic conditionals psi^K_ij(X_j | X_i, V) for every kinematic edge in both
  directions, each a mixture of Gaussians over the *relative* state of X_j in the
  frame of X_i (position offset rotated into X_i's axis and divided by its scale,
  rotation difference, log scale ratio, foreshortening of X_j);
- the fixed depth ordering of the parts for that view;
- which pairs of parts can occlude one another (the occlusion edges of Fig. 3b).

All are learned from the train clips seen through many virtual cameras.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from numpy.typing import DTypeLike
from scipy.special import logsumexp

from .body.skeleton import GAMMA, N_PARTS, PART_RADII
from .body import quaternion as quat
from .lift3d import ViewSampling, virtual_views

N_VIEWS = 8
#: Kinematic edges (parent, child) of the 10 parts (Fig. 3b, black).
KINEMATIC_EDGES = ((0, 1), (0, 2), (2, 3), (0, 4), (4, 5), (0, 6), (6, 7), (0, 8), (8, 9))
#: Both directions of every kinematic edge, the order of the model's arrays.
DIRECTED_EDGES = KINEMATIC_EDGES + tuple((b, a) for a, b in KINEMATIC_EDGES)
REL_DIM = 5


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi) (floor rather than %, several times faster)."""
    a = np.asarray(a)
    two_pi = a.dtype.type(2 * np.pi) if a.dtype.kind == "f" else 2 * np.pi
    return a - two_pi * np.floor((a + two_pi / 2) / two_pi)


def relative_state(Xa: np.ndarray, Xb: np.ndarray) -> np.ndarray:
    """X_b in the frame of X_a, shape broadcast(...) + (5,).

    r = (R(-phi_a) (c_b - c_a) / s_a, wrap(phi_b - phi_a), log(s_b / s_a), f_b).
    """
    return np.moveaxis(relative_rows(Xa, Xb), 0, -1)


def relative_rows(Xa: np.ndarray, Xb: np.ndarray, dtype: DTypeLike | None = None
                  ) -> np.ndarray:
    """:func:`relative_state` with the five components first: shape (5,) + broadcast(...)
    (what a (C 5, 5) x (5, N) product over many pairs wants), computed in the inputs'
    precision and stored as ``dtype`` (default: that precision; float32 from float64
    inputs: each row rounded once, as ``astype`` would)."""
    du, dv = Xb[..., 0] - Xa[..., 0], Xb[..., 1] - Xa[..., 1]
    c, s = np.cos(Xa[..., 2]), np.sin(Xa[..., 2])
    out = np.empty((REL_DIM,) + du.shape, np.result_type(du, c) if dtype is None else dtype)
    out[0] = (c * du + s * dv) / Xa[..., 3]
    out[1] = (-s * du + c * dv) / Xa[..., 3]
    out[2] = wrap_angle(Xb[..., 2] - Xa[..., 2])
    out[3] = np.log(Xb[..., 3] / Xa[..., 3])
    out[4] = Xb[..., 4]
    return out


def compose_state(Xa: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The inverse of :func:`relative_state`: X_b from X_a and r."""
    c, s = np.cos(Xa[..., 2]), np.sin(Xa[..., 2])
    dx = Xa[..., 3] * (c * r[..., 0] - s * r[..., 1])
    dy = Xa[..., 3] * (s * r[..., 0] + c * r[..., 1])
    return np.stack([Xa[..., 0] + dx, Xa[..., 1] + dy, wrap_angle(Xa[..., 2] + r[..., 2]),
                     Xa[..., 3] * np.exp(r[..., 3]), r[..., 4]], axis=-1)


def log_jacobian(Xa: np.ndarray, Xb: np.ndarray) -> np.ndarray:
    """log |d r / d X_b|: the density of X_b is the density of r times this."""
    return -2 * np.log(Xa[..., 3]) - np.log(Xb[..., 3])


def view_indices(poses: np.ndarray, camera_centres: np.ndarray) -> np.ndarray:
    """Discrete views (N,) of poses (N, 47) seen from camera centres (N, 3).

    The relative azimuth about world +Y of the body's facing direction (root +x on
    the ground) from the direction person -> camera, in 45° bins (as ``render``).
    """
    f = quat.to_matrix(poses[:, GAMMA])[:, :, 0]
    psi = np.arctan2(-f[:, 2], f[:, 0])
    c = camera_centres[:, [0, 2]] - poses[:, [0, 2]]
    alpha = np.arctan2(-c[:, 1], c[:, 0])
    return np.round((psi - alpha) / (2 * np.pi / N_VIEWS)).astype(int) % N_VIEWS


def mirror_view(view: int | np.ndarray) -> int | np.ndarray:
    """The view of a configuration's mirror interpretation.

    Reflecting the body through the plane perpendicular to the line of sight (its
    depth) leaves its image unchanged but exchanges left and right: the 2D pose seen
    in view V, with left and right parts swapped, is also the image of a body seen in
    the view whose azimuth is 180° - V's (facing the camera <-> back to it; a side
    view is its own mirror).
    """
    return (N_VIEWS // 2 - view) % N_VIEWS


@dataclass
class LimbModel:
    """The learned 2D loose-limbed model.

    Attributes
    ----------
    weights : ndarray of shape (V, E, C)
        Mixture weights of each view's directed edges (E = 18, order DIRECTED_EDGES).
    means : ndarray of shape (V, E, C, 5)
    covariances : ndarray of shape (V, E, C, 5, 5)
    depth_rank : ndarray of shape (V, 10)
        0 for the part nearest the camera in that view, 9 for the farthest.
    can_occlude : ndarray of shape (V, 10, 10), bool
        [v, a, b]: in view v, part a lies in front of part b and their images overlap
        often enough to matter.
    view_prior : ndarray of shape (V,)
    """

    weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    depth_rank: np.ndarray
    can_occlude: np.ndarray
    view_prior: np.ndarray
    _conditionals: dict = field(default_factory=dict, init=False, repr=False,
                                compare=False)

    def conditional(self, view: int, frm: int, to: int) -> "LimbConditional":
        """psi^K(X_to | X_from, V = view), made once (its Cholesky factors) and kept."""
        key = (view, frm, to)
        if key not in self._conditionals:
            e = DIRECTED_EDGES.index((frm, to))
            self._conditionals[key] = LimbConditional(
                self.weights[view, e], self.means[view, e], self.covariances[view, e])
        return self._conditionals[key]

    def occluders(self, view: int, part: int) -> list[int]:
        """Parts that can occlude ``part`` in ``view`` (they lie in front of it)."""
        return [int(a) for a in np.flatnonzero(self.can_occlude[view, :, part])]


@dataclass
class LimbConditional:
    """psi^K(X_to | X_from, V): a Gaussian mixture over relative states."""

    weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    BLOCK: ClassVar[int] = 2048    # pairs per block of log_density (kept in the cache)

    def __post_init__(self):
        self._chol = np.linalg.cholesky(self.covariances)
        P = np.swapaxes(np.linalg.inv(self._chol), 1, 2)        # (C, 5, 5): z_c = d P_c
        C = len(self.weights)
        # every component's z_c = P_c^T (r - mu_c) from one product P^T r: row c*5 + k
        self._proj_t = np.ascontiguousarray(
            P.transpose(1, 0, 2).reshape(REL_DIM, C * REL_DIM).T, np.float32)
        self._offset = np.einsum("cj,cjk->ck", self.means, P).reshape(
            C * REL_DIM, 1).astype(np.float32)                     # mu_c P_c
        # wrapping the angle difference by -2 pi k moves z_c by -2 pi k P_c[2]
        self._wrap_step = (2 * np.pi * P[:, 2, :, None]).astype(np.float32)   # (C, 5, 1)
        self._mean_angle = self.means[:, 2:3].astype(np.float32)              # (C, 1)
        log_norm = (np.log(np.maximum(self.weights, 1e-300))
                    - np.sum(np.log(np.diagonal(self._chol, axis1=1, axis2=2)), 1)
                    - 0.5 * REL_DIM * np.log(2 * np.pi))
        self._log_norm32 = log_norm.astype(np.float32)

    def log_density(self, x_from: np.ndarray, x_to: np.ndarray) -> np.ndarray:
        """log psi(x_to[m] | x_from[n]), shape (n, m).

        All mixture components in one (n m, 5) x (5, C 5) product: z_c = L_c^-1 (r -
        mu_c), the angle difference wrapped to [-pi, pi) per component,
        log N = log w_c - log|L_c| - 5/2 log 2 pi - |z_c|^2 / 2, then log-sum-exp over
        c. In float32, in blocks of pairs that stay in the cache.
        """
        n, m = len(x_from), len(x_to)
        r = relative_rows(x_from[:, None], x_to[None], np.float32)            # (5, n, m)
        r = r.reshape(REL_DIM, n * m)
        lp = np.empty(n * m, np.float32)
        for s in range(0, n * m, self.BLOCK):
            lp[s:s + self.BLOCK] = self._log_mixture(r[:, s:s + self.BLOCK])
        return lp.reshape(n, m).astype(np.float64) + log_jacobian(x_from[:, None], x_to[None])

    def _log_mixture(self, r: np.ndarray) -> np.ndarray:
        """log sum_c w_c N(r; mu_c, Sigma_c) at relative states r (5, N) (components
        first, :func:`relative_rows`), float32 (N,)."""
        C = len(self.weights)
        # OpenBLAS's float32 kernels can raise the FE_INVALID flag on finite inputs
        # (numpy issues 13173, 24067): `make bench` printed "invalid value encountered
        # in matmul" from a worker once, while every frame of that clip run serially
        # under np.errstate(invalid="raise") raised nothing. The values are unaffected.
        with np.errstate(invalid="ignore"):
            z = self._proj_t @ r                               # (C 5, N)
        z -= self._offset
        z = z.reshape(C, REL_DIM, r.shape[1])
        k = np.floor((r[2] - self._mean_angle + np.float32(np.pi)) / np.float32(2 * np.pi))
        z -= k[:, None, :] * self._wrap_step                   # wrap(phi - mu_c) per c
        q = self._log_norm32[:, None] - np.float32(0.5) * np.einsum("ckn,ckn->cn", z, z)
        top = q.max(axis=0)
        return top + np.log(np.exp(q - top).sum(axis=0))

    def sample(self, x_from: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        k = rng.choice(len(self.weights), size=len(x_from), p=self.weights / self.weights.sum())
        eps = rng.standard_normal((len(x_from), REL_DIM))
        r = self.means[k] + np.einsum("nij,nj->ni", self._chol[k], eps)
        out = compose_state(x_from, r)
        out[:, 4] = np.clip(out[:, 4], 0.0, 1.2)
        return out


# ------------------------------------------------------------------ learning
@dataclass(frozen=True)
class LimbTraining:
    """Options of train-limbs."""

    views: ViewSampling = ViewSampling(views_per_pose=32)
    components: int = 6
    overlap_fraction: float = 0.05
    seed: int = 0


def training_states(poses: np.ndarray, views: ViewSampling):
    """2D part states (N, 10, 5) in normalised coordinates (focal 1), their views (N,)
    and part depths (N, 10), from poses seen by virtual cameras."""
    vv = virtual_views(poses, views)
    T, V = vv.R.shape[:2]
    ends = vv.ends.reshape(T * V, N_PARTS, 2, 2)
    s = 1.0 / vv.depths.reshape(T * V, N_PARTS)
    from .body.state2d import states_from_endpoints
    X = states_from_endpoints(ends, s)
    views_idx = view_indices(np.repeat(vv.poses, V, axis=0), vv.eye.reshape(-1, 3))
    return X, views_idx, vv.depths.reshape(T * V, N_PARTS)


def _segments_overlap(Xa: np.ndarray, Xb: np.ndarray, wa: float, wb: float) -> np.ndarray:
    """Whether two parts' trapezoids (approximated by their axes thickened by the mean
    half-widths wa, wb, in units of scale) overlap, per row (N,)."""
    from .body.state2d import endpoints_from_states
    t = np.linspace(0, 1, 7)
    ea, eb = endpoints_from_states(Xa[:, None])[:, 0], endpoints_from_states(Xb[:, None])[:, 0]
    pa = ea[:, None, 0] + t[None, :, None] * (ea[:, None, 1] - ea[:, None, 0])
    pb = eb[:, None, 0] + t[None, :, None] * (eb[:, None, 1] - eb[:, None, 0])
    dmin = np.min(np.linalg.norm(pa[:, :, None] - pb[:, None], axis=-1), axis=(1, 2))
    return dmin < (wa * Xa[:, 3] + wb * Xb[:, 3])


def fit_limb_model(poses: np.ndarray, options: LimbTraining = LimbTraining()) -> LimbModel:
    """Learn the view-based 2D loose-limbed model from training poses (T, 47)."""
    from sklearn.mixture import GaussianMixture
    X, view, depth = training_states(poses, options.views)
    C, E = options.components, len(DIRECTED_EDGES)
    W = np.zeros((N_VIEWS, E, C))
    MU = np.zeros((N_VIEWS, E, C, REL_DIM))
    COV = np.tile(np.eye(REL_DIM), (N_VIEWS, E, C, 1, 1))
    rank = np.zeros((N_VIEWS, N_PARTS), int)
    occl = np.zeros((N_VIEWS, N_PARTS, N_PARTS), bool)
    prior = np.bincount(view, minlength=N_VIEWS).astype(float) + 1.0
    half = PART_RADII.mean(axis=1)
    for v in range(N_VIEWS):
        sel = view == v
        Xv = X[sel]
        if len(Xv) < 10 * C:
            raise ValueError(f"view {v}: only {len(Xv)} training states")
        for e, (a, b) in enumerate(DIRECTED_EDGES):
            r = relative_state(Xv[:, a], Xv[:, b])
            g = GaussianMixture(C, covariance_type="full", reg_covar=1e-4,
                                random_state=options.seed).fit(r)
            W[v, e], MU[v, e], COV[v, e] = g.weights_, g.means_, g.covariances_
        rel_depth = depth[sel] - depth[sel][:, :1]
        rank[v] = np.argsort(np.argsort(rel_depth.mean(axis=0)))
        for a in range(N_PARTS):
            for b in range(N_PARTS):
                if a == b or rank[v, a] >= rank[v, b]:
                    continue
                frac = _segments_overlap(Xv[:, a], Xv[:, b], half[a], half[b]).mean()
                occl[v, a, b] = frac >= options.overlap_fraction
    return LimbModel(W, MU, COV, rank, occl, prior / prior.sum())
