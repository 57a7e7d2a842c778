"""Limb proposals (paper §4.1) and the local part likelihoods phi(I | X_i) (§4.2).

**Likelihood.** Under pixel independence (§4.2), with every pixel that no part covers
explained by the background, the image likelihood factors into one term per part:
the product over the part's pixels of p_fg / p_bg. Each part's local likelihood also
asks that a band just outside its two sides be background, so a part does not score
high anywhere inside a large blob::

    log phi(I | X_i) = 1/KAPPA * [ sum_{x in trapezoid} l(x) - sum_{x in side bands} l(x) ]
    l(x) = log p_fg(x) / (1 - p_fg(x)),   p_fg clipped to [EPS, 1-EPS]  (bounded, robust)

KAPPA (px^2 per independent observation) accounts for neighbouring pixels being
correlated (blur, smoothing of the foreground map). The sums are evaluated on a fixed
grid of sample points in the part's local frame (``N_ALONG`` stations along the axis;
three points across the inside, one in each side band) by bilinear lookup: each sum is
(area of the region) x (mean of l over the region's sample points).

*Normalisation:* the means run over the points that are used, the areas are those of
the whole part, so a partly occluded part is scored on the points that remain and is
neither rewarded nor penalised for having fewer of them. Each mean carries a
pseudo-point (weight PSEUDO) of l = 0 ("no evidence"), so a part whose points are all occluded gets
log phi = 0, the value of an uninformative image.

**Occlusion** (§4.2, [21]): with a known depth order, the sample points of part i
that fall inside the trapezoid of any part in front of it (the ``occluders``) carry no
evidence about part i and are ignored.

**Colour** (optional): a per-part Lab Gaussian against a generic foreground Gaussian
adds a bounded log ratio to each inside point, combined by independence.

**Proposals** (§4.1): the state space is discretised (positions on a stride over the
foreground, K rotations, a few scales and foreshortenings); the same sums are
evaluated at every discrete state as box sums on integral images of the log-ratio
map rotated by each angle (O(1) per state); the best few hundred per part are
rescored with :func:`part_log_likelihood` in both axis directions, and after
non-maximum suppression the ``n_keep`` most likely states are the part's proposals.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Sequence

import cv2
import numpy as np

from .body.camera import Camera
from .body.skeleton import N_PARTS, PART_LENGTHS, PART_RADII
from .errors import ConfigError
from .features import LOG_RATIO_MIN, Features, compute_features

#: Stations along the axis and the local coordinates of the sample points.
N_ALONG = 8
#: Across-axis positions of the inside points, as fractions of the local radius.
INSIDE_FRACTIONS = (-2 / 3, 0.0, 2 / 3)   # midpoint rule across the width
#: Width of the outside band beyond each side: max(OUT_MIN_PX, OUT_FRACTION * r) px.
OUT_FRACTION = 0.8
OUT_MIN_PX = 3.0
#: Pixels per independent observation (px^2): the pixel-independence sums are divided
#: by it. It only sets the overall sharpness of phi.
KAPPA = 16.0
#: Weight of the l = 0 ("no evidence") pseudo-point in each mean (keeps a part with
#: only one or two unoccluded points from scoring as if fully seen).
PSEUDO = 0.25


# ------------------------------------------------------------------ sample grid
def _local_grid() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The sample points in the part frame.

    Returns
    -------
    t : ndarray (P,)  along-axis coordinate in [-1, 1] (proximal -1, distal +1)
    wf : ndarray (P,)  across-axis offset as a multiple of the local radius r(t)
    wo : ndarray (P,)  sign of the outside-band offset (0 for inside points)
    inside : ndarray (P,) bool
    """
    t_st = (np.arange(N_ALONG) + 0.5) / N_ALONG * 2 - 1
    t, wf, wo, inside = [], [], [], []
    for tk in t_st:
        for w in INSIDE_FRACTIONS:
            t.append(tk), wf.append(w), wo.append(0.0), inside.append(True)
        for sgn in (-1.0, 1.0):
            t.append(tk), wf.append(sgn), wo.append(sgn), inside.append(False)
    return np.array(t), np.array(wf), np.array(wo), np.array(inside)


GRID_T, GRID_WF, GRID_WO, GRID_INSIDE = _local_grid()
N_POINTS = len(GRID_T)


def sample_points(X: np.ndarray, part: int) -> np.ndarray:
    """Pixel positions of the sample points of part ``part`` at states X.

    Parameters
    ----------
    X : ndarray of shape (n, 5)
    part : int

    Returns
    -------
    ndarray of shape (n, N_POINTS, 2)
    """
    X = np.asarray(X, float)
    half = 0.5 * X[:, 3] * X[:, 4] * PART_LENGTHS[part]                   # px
    r0, r1 = X[:, 3:4] * PART_RADII[part, 0], X[:, 3:4] * PART_RADII[part, 1]
    r = r0 + (r1 - r0) * (GRID_T + 1) / 2                                 # r(t) (n,P)
    w = GRID_WF * r + GRID_WO * 0.5 * _band(r)            # outside: the band's middle
    return part_frame_points(X, GRID_T * half[:, None], w)


def part_frame_points(X: np.ndarray, along: np.ndarray, across: np.ndarray) -> np.ndarray:
    """Image points c + along a + across n (n, Q, 2) of part states X (n, 5): ``along``
    and ``across`` (n, Q) px along the part's axis a = (cos phi, sin phi) and its normal
    n = (-sin phi, cos phi) from its centre c (x and y apart: numpy is slow on a
    broadcast last axis of length 2)."""
    cs, sn = np.cos(X[:, 2:3]), np.sin(X[:, 2:3])                        # (n, 1)
    return np.stack([X[:, :1] + along * cs + across * -sn,
                     X[:, 1:2] + along * sn + across * cs], axis=-1)


def _band(r: np.ndarray) -> np.ndarray:
    """Width (px) of the outside band beside a side of local radius r (px)."""
    return np.maximum(OUT_MIN_PX, OUT_FRACTION * r)


#: Where along a part (0 proximal, 1 distal) its side bands' mean width is taken.
_BAND_T = np.linspace(0, 1, 5)


def region_areas(X: np.ndarray, part: int) -> tuple[np.ndarray, np.ndarray]:
    """Areas (px^2) of the trapezoid and of its two side bands, each of shape (n,)."""
    X = np.atleast_2d(np.asarray(X, float))
    length = X[:, 3] * X[:, 4] * PART_LENGTHS[part]
    r0, r1 = X[:, 3] * PART_RADII[part, 0], X[:, 3] * PART_RADII[part, 1]
    a_in = length * (r0 + r1)                        # length x mean width 2 (r0 + r1) / 2
    band = _band(r0[:, None] + (r1 - r0)[:, None] * _BAND_T).mean(1)
    return a_in, 2 * length * band


def inside_trapezoids(points: np.ndarray, occluders: np.ndarray,
                      occluder_parts: Sequence[int]) -> np.ndarray:
    """Whether points lie inside any of the occluders' trapezoids.

    Parameters
    ----------
    points : ndarray of shape (n, P, 2), or (1, P, 2) for the same points for every
        set of occluders
    occluders : ndarray of shape (m, 5) or (n, m, 5)
    occluder_parts : sequence of m part indices

    Returns
    -------
    ndarray of shape (n, P), bool
    """
    occ = np.asarray(occluders, float)
    occ = occ if occ.ndim == 3 else occ[None]                             # (n|1, m, 5)
    parts = np.asarray(occluder_parts, int)
    m = occ.shape[1]
    # each occluder's frame, for all points in one product F [x y 1]^T: along its axis
    # a = (cos phi, sin phi), (p - c) . a (rows 0..m-1 of F), and across it,
    # (p - c) . (-sin phi, cos phi) (rows m..2m-1)
    cs, sn = np.cos(occ[..., 2]), np.sin(occ[..., 2])                    # (n|1, m)
    F = np.empty((len(occ), 2 * m, 3))
    F[:, :m, 0], F[:, :m, 1], F[:, :m, 2] = cs, sn, -(occ[..., 0] * cs + occ[..., 1] * sn)
    F[:, m:, 0], F[:, m:, 1], F[:, m:, 2] = -sn, cs, occ[..., 0] * sn - occ[..., 1] * cs
    n, P = points.shape[:2]
    if len(occ) == 1:         # one set of occluders for all: a single (2m, 3) x (3, n P)
        h = np.empty((3, n, P))                                           # [x y 1]^T
        h[0], h[1], h[2] = points[..., 0], points[..., 1], 1.0
        frame = (F[0] @ h.reshape(3, n * P)).reshape(2 * m, n, P)
    else:
        h = np.empty((n, 3, P))
        h[:, 0], h[:, 1], h[:, 2] = points[..., 0], points[..., 1], 1.0
        frame = np.moveaxis(F @ h, 1, 0)                                  # (2m, n, P)
    # inside: |along| <= half length, and |across| <= the radius there, which is
    # linear along the axis: r = s (R0 + R1) / 2 + s (R1 - R0) / 2 along / half
    half = 0.5 * occ[..., 3] * occ[..., 4] * PART_LENGTHS[parts]          # (n|1, m)
    mid = occ[..., 3] * (PART_RADII[parts, 0] + PART_RADII[parts, 1]) / 2
    slope = occ[..., 3] * (PART_RADII[parts, 1] - PART_RADII[parts, 0]) / 2 / \
        np.maximum(half, 1e-9)
    # (the same closed trapezoids as taking p - c first; a point within ~1e-12 px of a
    # side may round to the other answer). The m occluders are OR-ed in turn: numpy is
    # slow on a short last axis.
    out = np.zeros(frame.shape[1:], bool)
    for k in range(m):
        along, across = frame[k], frame[m + k]
        out |= (np.abs(along) <= half[:, k:k + 1]) & \
            (np.abs(across) <= mid[:, k:k + 1] + slope[:, k:k + 1] * along)
    return out


def bilinear(image: np.ndarray, pts: np.ndarray, border: float) -> np.ndarray:
    """Bilinear lookup of ``image`` (H, W), or of every channel of ``image`` (H, W, C)
    at once, at points (n, P, 2) -> (n, P) or (n, P, C) float32; ``border`` off the
    image."""
    n, P = pts.shape[:2]
    out = np.empty((n, P) + image.shape[2:], np.float32)
    step = 30000  # cv2.remap maps are limited to SHRT_MAX rows
    for i in range(0, n, step):
        m = pts[i:i + step].astype(np.float32)          # one (x, y) map (CV_32FC2)
        out[i:i + step] = cv2.remap(image, m, None, cv2.INTER_LINEAR,
                                    borderMode=cv2.BORDER_CONSTANT,
                                    borderValue=(border,) * 4)
    return out


# ------------------------------------------------------------------ colour
@dataclass(frozen=True)
class ColourModel:
    """Per-part colour Gaussians in Lab against a generic foreground colour Gaussian.

    The colour term of an inside sample point is the bounded log likelihood ratio
    ``clip(log N(c; mu_i, S_i) - log N(c; mu_fg, S_fg), -clip, clip)``; combined with
    the silhouette term by independence (§4.2: "silhouette and color features ...
    combine them using an independence assumption").

    Attributes
    ----------
    means : ndarray (10, 3);  covs : ndarray (10, 3, 3)
    fg_mean : ndarray (3,);   fg_cov : ndarray (3, 3)
    weight : float  weight of the colour term relative to the silhouette term
    clip : float    bound of each point's log ratio
    """

    means: np.ndarray
    covs: np.ndarray
    fg_mean: np.ndarray
    fg_cov: np.ndarray
    weight: float = 0.5
    clip: float = 3.0

    def log_ratio(self, lab: np.ndarray, part: int) -> np.ndarray:
        """Bounded log N(c; part) - log N(c; fg) of Lab colours (..., 3)."""
        return np.clip(_log_gauss(lab, self.means[part], self.covs[part]) -
                       _log_gauss(lab, self.fg_mean, self.fg_cov), -self.clip, self.clip)


def _log_gauss(x: np.ndarray, mu: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """log N(x; mu, cov) + 3/2 log 2 pi at colours x (..., 3), float64 (...,).

    The quadratic form d^T S^-1 d as the sum of its nine terms d_i (S^-1)_ij d_j in
    turn (the values and order of einsum's ``...i,ij,...j``, without its slow generic
    loop over a short last axis)."""
    inv = np.linalg.inv(cov)
    d = [x[..., i] - mu[i] for i in range(3)]                    # x - mu, by channel
    terms = [d[i] * inv[i, j] * d[j] for i in range(3) for j in range(3)]
    q = sum(terms[1:], terms[0])                                 # left to right
    return -0.5 * (q + np.log(np.linalg.det(cov)))


def fit_colour_model(labs: Sequence[np.ndarray], fgs: Sequence[np.ndarray],
                     states: Sequence[np.ndarray], weight: float = 0.5,
                     min_points: int = 20) -> ColourModel:
    """Fit per-part Lab Gaussians from pixels under likely part locations.

    Parameters
    ----------
    labs : sequence of ndarray (H, W, 3)   frames in Lab
    fgs : sequence of ndarray (H, W)        their p(foreground)
    states : sequence of ndarray (10, k, 5) likely states of each part (e.g. the top
        silhouette-only proposals, or a labelled frame's) in each frame; rows with NaN
        (a part not labelled) are left out
    weight : float
    min_points : int
        A part with fewer foreground inside points gets the generic fg Gaussian.

    Returns
    -------
    ColourModel
    """
    per_part = [[] for _ in range(N_PARTS)]
    all_fg = []
    for lab, fg, st in zip(labs, fgs, states):
        all_fg.append(lab[fg > 0.5])
        for p in range(N_PARTS):
            known = st[p][np.all(np.isfinite(st[p]), axis=1)]
            pts = sample_points(known, p)[:, GRID_INSIDE].reshape(-1, 2)
            ij = np.round(pts).astype(int)
            ok = (ij[:, 0] >= 0) & (ij[:, 0] < fg.shape[1]) & (ij[:, 1] >= 0) & \
                (ij[:, 1] < fg.shape[0])
            ij = ij[ok]
            ok = fg[ij[:, 1], ij[:, 0]] > 0.5
            per_part[p].append(lab[ij[ok, 1], ij[ok, 0]])
    allc = np.concatenate(all_fg) if all_fg else np.zeros((0, 3))
    if len(allc) < min_points:
        allc = np.array([[50.0, 0, 0], [60.0, 10, 10], [40.0, -10, -10]])
    reg = np.diag([4.0, 4.0, 4.0])
    fg_mean, fg_cov = allc.mean(0), np.cov(allc.T) + reg
    means, covs = np.tile(fg_mean, (N_PARTS, 1)), np.tile(fg_cov, (N_PARTS, 1, 1))
    for p in range(N_PARTS):
        c = np.concatenate(per_part[p]) if per_part[p] else np.zeros((0, 3))
        if len(c) >= min_points:
            means[p], covs[p] = c.mean(0), np.cov(c.T) + reg
    return ColourModel(means, covs, fg_mean, fg_cov, weight=weight)


# ------------------------------------------------------------------ likelihood
def part_log_likelihood(features: Features, X: np.ndarray, part: int,
                        occluders: np.ndarray | None = None,
                        occluder_parts: Sequence[int] | None = None,
                        colour_model: ColourModel | None = None,
                        effective_points: float | None = None) -> np.ndarray:
    """The local image log-likelihood log phi(I | X_i) of part ``part`` at n states.

    See the module docstring for the sample grid, the bounded pixel terms, the
    normalisation and the occlusion rule.

    Parameters
    ----------
    features : Features
    X : ndarray of shape (n, 5)
        Part states (u, v, phi, s, f).
    part : int
        Index into PART_NAMES.
    occluders : ndarray of shape (m, 5) or (n, m, 5), optional
        States of the parts in front of this one (the same for every state, or one
        set per state).
    occluder_parts : sequence of m ints, optional
        The part index of each occluder.
    colour_model : ColourModel, optional
        Adds the colour log ratio of the inside points (independence).
    effective_points : float, optional
        Count every part as this many independent observations instead of its area
        / KAPPA: the score is then a mean evidence per point times a constant, which
        does not grow with the part's size (a part stretched along a run of
        foreground gains nothing). Used by PAMPAS, where the size is left to the
        kinematic conditionals.

    Returns
    -------
    ndarray of shape (n,), float64
    """
    X = np.atleast_2d(np.asarray(X, float))
    n = len(X)
    if n == 0:
        return np.zeros(0)
    pts = sample_points(X, part)                                          # (n, P, 2)
    l = bilinear(features.log_ratio, pts, LOG_RATIO_MIN)
    # inside: l = log p_fg/p_bg should be high; side bands: -l should be high
    ll = np.where(GRID_INSIDE, l, -l).astype(np.float64)
    use = np.ones((n, N_POINTS), bool)
    if occluders is not None and occluder_parts is not None and len(occluder_parts):
        use &= ~inside_trapezoids(pts, occluders, occluder_parts)     # ignored (§4.2)
    if colour_model is not None:
        lab = bilinear(features.lab, pts, 0.0)                           # (n, P, 3)
        col = colour_model.log_ratio(lab, part)
        ll = ll + np.where(GRID_INSIDE, colour_model.weight * col, 0.0)
    a_in, a_out = region_areas(X, part)
    if effective_points is not None:
        k = effective_points * KAPPA / np.maximum(a_in, 1e-9)
        a_in, a_out = a_in * k, a_out * k
    return _normalised_sum(ll, use, a_in, a_out)


def _normalised_sum(ll: np.ndarray, use: np.ndarray, a_in: np.ndarray,
                    a_out: np.ndarray) -> np.ndarray:
    """(A_in mean_in + A_out mean_out) / KAPPA over the used points (PSEUDO l = 0
    pseudo-points in each mean)."""
    inside = use & GRID_INSIDE
    outside = use & ~GRID_INSIDE
    m_in = (ll * inside).sum(1) / (inside.sum(1) + PSEUDO)
    m_out = (ll * outside).sum(1) / (outside.sum(1) + PSEUDO)
    return (a_in * m_in + a_out * m_out) / KAPPA


# ------------------------------------------------------------------ proposals
@dataclass(frozen=True)
class ProposalConfig:
    """Options of the proposal search (§4.1).

    Attributes
    ----------
    n_keep : int
        Proposals kept per part (the paper: 100).
    angles : int
        Rotations searched over [0, pi); both axis directions are rescored.
    stride : int
        Position stride (px) over the foreground.
    foreshortening : tuple of float
        Foreshortening steps f.
    scales : int
        Scale steps within the scale range (geometric).
    scale_margin : float
        The scale range is [s0 / (1 + m), s0 * (1 + m)] around the ground-plane estimate.
    rescore : int
        Box-sum candidates per part rescored with the exact likelihood.
    nms_px, nms_fraction : float
        Non-maximum suppression cell of the centres: the larger of nms_px and
        nms_fraction x the part's length (px) at the median scale; angle cell
        2 pi / angles. One proposal per cell (the best).
    fg_min : float
        Candidate centres lie where p(fg) exceeds this.
    colour_weight : float
        Weight of the colour term in the second pass (0: silhouette only).
    colour_frames : int
        Frames of the first (silhouette-only) pass that fit the colour model.
    min_person_px : int
        A frame with fewer foreground pixels (p(fg) > fg_min) than this shows no person:
        it is reported, and the later stages do not trust its image.
    """

    n_keep: int = 100
    angles: int = 16
    stride: int = 3
    foreshortening: tuple = (1.0, 0.8, 0.6, 0.4)
    scales: int = 2
    scale_margin: float = 0.3
    rescore: int = 600
    nms_px: float = 4.0
    nms_fraction: float = 0.3
    fg_min: float = 0.5
    min_person_px: int = 400
    colour_weight: float = 0.0
    colour_frames: int = 8

    def __post_init__(self):
        checks = {"n_keep": self.n_keep >= 1, "angles": self.angles >= 1,
                  "stride": self.stride >= 1, "scales": self.scales >= 1,
                  "foreshortening": len(self.foreshortening) >= 1 and
                  all(0 < f <= 1.5 for f in self.foreshortening),
                  "scale_margin": 0 <= self.scale_margin < 5,
                  "rescore": self.rescore >= self.n_keep, "nms_px": self.nms_px > 0,
                  "nms_fraction": self.nms_fraction >= 0,
                  "fg_min": 0 <= self.fg_min < 1, "colour_weight": self.colour_weight >= 0,
                  "colour_frames": self.colour_frames >= 1}
        for k, ok in checks.items():
            if not ok:
                raise ConfigError(f"proposals.{k}: invalid value {getattr(self, k)!r}")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["foreshortening"] = list(self.foreshortening)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "ProposalConfig":
        """The inverse of :meth:`to_dict`, for a config recorded in an artifact: settings
        it does not hold keep their defaults, settings no longer known are ignored."""
        known = {k: v for k, v in d.items() if k in cls.__dataclass_fields__}
        if "foreshortening" in known:
            known["foreshortening"] = tuple(known["foreshortening"])
        return cls(**known)


@dataclass(frozen=True)
class ProposalGrid:
    """The discretised part state space of one frame (shared by all parts).

    Attributes
    ----------
    angles : ndarray (K,)      rotations in [0, pi)
    maps : list of K tuples (A (2, 3) affine image->rotated, integral image of the
        rotated log-ratio map, candidate centres (c, 2) in rotated coordinates)
    """

    angles: np.ndarray
    maps: list
    foreshortening: np.ndarray
    stride: int


def make_grid(features: Features, config: ProposalConfig,
              scale_range: tuple = (80.0, 160.0)) -> ProposalGrid:
    """Rotate the log maps by each angle (cv2.warpAffine), integrate them
    (cv2.integral) and place candidate centres on a stride where p(fg) is high.

    Only the bounding box of the foreground (plus a margin) is rotated; the rotated
    maps are padded by the largest box extent at ``scale_range[1]`` so that box
    corners never leave them (no clipping in the inner loop).
    """
    H, W = features.shape
    mask = features.fg > config.fg_min
    ys, xs = np.nonzero(mask)
    coarse = 1
    if len(xs) < 10:  # nothing moving: search the whole image coarsely
        x0, y0, x1, y1 = 0, 0, W, H
        mask = np.ones_like(mask)
        coarse = 8    # at the fine stride: 12 s and 0.7 GB for one empty frame
    else:
        x0, x1 = xs.min(), xs.max() + 1
        y0, y1 = ys.min(), ys.max() + 1
    margin = 40
    x0, y0 = max(0, x0 - margin), max(0, y0 - margin)
    x1, y1 = min(W, x1 + margin), min(H, y1 + margin)
    roi = (slice(y0, y1), slice(x0, x1))
    lr = features.log_ratio[roi]
    m8 = mask[roi].astype(np.uint8)
    s_max = float(scale_range[1])
    pad = int(np.ceil(0.5 * max(config.foreshortening) * s_max * PART_LENGTHS.max() +
                      s_max * PART_RADII.max() * (1 + OUT_FRACTION) + OUT_MIN_PX)) + 3
    h, w = lr.shape
    corners = np.array([[0, 0], [w, 0], [0, h], [w, h]], float)
    angles = np.arange(config.angles) * np.pi / config.angles
    maps = []
    for phi in angles:
        c, s = np.cos(phi), np.sin(phi)
        Rm = np.array([[c, s], [-s, c]])                 # axis direction -> +x
        q = corners @ Rm.T
        off = -q.min(0) + pad
        size = np.ceil(q.max(0) + off).astype(int) + 1 + pad
        A = np.hstack([Rm, off[:, None]])
        kw = dict(dsize=(int(size[0]), int(size[1])), flags=cv2.INTER_LINEAR,
                  borderMode=cv2.BORDER_CONSTANT)
        rr = cv2.warpAffine(lr, A, borderValue=LOG_RATIO_MIN, **kw)
        rm = cv2.warpAffine(m8, A, flags=cv2.INTER_NEAREST, dsize=kw["dsize"])
        st = config.stride * coarse
        cy, cx = np.nonzero(rm[::st, ::st])
        centres = np.stack([cx * st, cy * st], axis=-1).astype(np.float64)
        # image coordinates of the full frame: p = Rm^T (q - off) + (x0, y0)
        A_img = np.hstack([Rm, (off - Rm @ np.array([x0, y0], float))[:, None]])
        maps.append((A_img, cv2.integral(rr), centres))
    return ProposalGrid(angles=angles, maps=maps,
                        foreshortening=np.asarray(config.foreshortening, float),
                        stride=config.stride)


def _row_spans(I: np.ndarray, xa: np.ndarray, xb: np.ndarray, y: np.ndarray) -> np.ndarray:
    """F(y) = I[y, xb] - I[y, xa]: the integral up to row y of the columns [xa, xb), so
    that the box [xa, xb) x [ya, yb) sums to F(yb) - F(ya) (flat gathers)."""
    flat = I.ravel()
    row = y * I.shape[1]
    return flat[row + xb] - flat[row + xa]


def _box_scores(grid: ProposalGrid, part: int, scales: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Box-sum approximation of the likelihood at every discrete state.

    In the map rotated by phi the part is an axis-aligned box of half-length
    h = f s L / 2 and half-width r = s (r0 + r1) / 2; the outside bands are the boxes
    of width max(OUT_MIN_PX, OUT_FRACTION r) beyond each side. The pixel sums of the
    likelihood are box sums (O(1) per state from the integral image).

    Returns
    -------
    states : ndarray (N, 5);  scores : ndarray (N,)
    """
    fs = grid.foreshortening
    S, F = np.meshgrid(scales, fs, indexing="ij")
    S, F = S.ravel(), F.ravel()                                   # (C,) combos
    hl = np.maximum(1, np.round(0.5 * F * S * PART_LENGTHS[part])).astype(int)
    r = S * PART_RADII[part].mean()
    ri = np.maximum(1, np.round(r)).astype(int)
    bw = np.maximum(1, np.round(_band(r))).astype(int)
    out_states, out_scores = [], []
    for phi, (A, I, centres) in zip(grid.angles, grid.maps):
        if len(centres) == 0:
            continue
        cx = centres[:, 0].astype(int)[:, None]
        cy = centres[:, 1].astype(int)[:, None]
        # the band above, the part and the band below share their row boundaries
        xa, xb = cx - hl, cx + hl
        F0, F1 = _row_spans(I, xa, xb, cy - ri - bw), _row_spans(I, xa, xb, cy - ri)
        F2, F3 = _row_spans(I, xa, xb, cy + ri), _row_spans(I, xa, xb, cy + ri + bw)
        s_in, s_up, s_dn = F2 - F1, F1 - F0, F3 - F2
        score = (s_in - s_up - s_dn) / KAPPA                               # (c, C)
        # image position of the centres
        Rm, off = A[:, :2], A[:, 2]
        img = (centres - off) @ Rm                                          # Rm^T (q - off)
        n_c, n_k = score.shape
        st = np.empty((n_c, n_k, 5))
        st[..., 0], st[..., 1] = img[:, 0:1], img[:, 1:2]
        st[..., 2] = phi
        st[..., 3], st[..., 4] = S, F
        out_states.append(st.reshape(-1, 5))
        out_scores.append(score.ravel())
    if not out_states:
        return np.zeros((0, 5)), np.zeros(0)
    return np.concatenate(out_states), np.concatenate(out_scores)


def _cell_nms(states: np.ndarray, scores: np.ndarray, cell_px: float, cell_rad: float,
              period: float, preselect: int | None = None, limit: int | None = None
              ) -> np.ndarray:
    """Indices of the best state per (u, v, phi) cell, best first (vectorised).

    With ``preselect``, only the ``preselect`` best states enter (argpartition). With
    ``limit``, only the first ``limit`` cells are returned, found first among the best
    ``PREFIX_FACTOR * limit`` states: these are a prefix of the score order (ties at
    its end included), so the cells whose best state lies in it come first, in the
    same order as among all the states; only when the prefix holds fewer than
    ``limit`` cells are all the states ordered.
    """
    if len(states) == 0:
        return np.zeros(0, int)
    idx = np.arange(len(scores))
    if preselect is not None and preselect < len(scores):
        idx = np.argpartition(-scores, preselect)[:preselect]
    nb = max(1, int(round(period / cell_rad)))

    def cell_keys(i: np.ndarray) -> np.ndarray:
        st = states[i]
        ku = np.floor(st[:, 0] / cell_px).astype(np.int64) + (1 << 15)
        kv = np.floor(st[:, 1] / cell_px).astype(np.int64) + (1 << 15)
        ka = np.round(np.mod(st[:, 2], period) / cell_rad).astype(np.int64) % nb
        return (ku << 32) | (kv << 12) | ka

    if limit is not None and PREFIX_FACTOR * limit < len(idx):
        s = scores[idx]
        k = len(s) - PREFIX_FACTOR * limit
        threshold = np.partition(s, k)[k]
        best = idx[s >= threshold]                   # idx's order kept: ties as before
        cells = _first_per_cell(cell_keys(best), best, scores)
        if len(cells) >= limit:
            return cells[:limit]
    cells = _first_per_cell(cell_keys(idx), idx, scores)
    return cells if limit is None else cells[:limit]


#: :func:`_cell_nms` with a ``limit`` first looks for its cells among this many times
#: ``limit`` best states (600 cells of a walking frame's 24,000 preselected part states
#: lay among the best 2,700-4,300).
PREFIX_FACTOR = 10


def _first_per_cell(key: np.ndarray, idx: np.ndarray, scores: np.ndarray) -> np.ndarray:
    """The states ``idx`` (with cell keys ``key``) in descending score order (stable:
    ties in idx's order), and the first of each cell kept, in that order."""
    order = idx[np.argsort(-scores[idx], kind="stable")]
    _, first = np.unique(_keys_in_order(key, idx, order), return_index=True)
    return order[np.sort(first)]


def _keys_in_order(key: np.ndarray, idx: np.ndarray, order: np.ndarray) -> np.ndarray:
    """``key`` (aligned with ``idx``) re-indexed to follow ``order`` (a permutation of idx)."""
    pos = np.empty(int(idx.max()) + 1, np.int64)
    pos[idx] = np.arange(len(idx))
    return key[pos[order]]


def propose(features: Features, part: int, n_keep: int = 100,
            grid: ProposalGrid | None = None, scale_range: tuple = (80.0, 160.0),
            colour_model: ColourModel | None = None,
            config: ProposalConfig = ProposalConfig()) -> tuple[np.ndarray, np.ndarray]:
    """The n_keep most likely discrete states of one part (§4.1).

    Parameters
    ----------
    features : Features
    part : int
    n_keep : int
    grid : ProposalGrid, optional
        The rotated integral maps (made from ``features`` and ``config`` if None).
    scale_range : (s_min, s_max)
        Pixels per metre (see :func:`scale_range`).
    colour_model : ColourModel, optional
        Used in the exact rescoring.
    config : ProposalConfig

    Returns
    -------
    states : ndarray of shape (n_keep, 5)
    scores : ndarray of shape (n_keep,)
        log phi(I | X_i) of each state, best first.
    """
    grid = grid if grid is not None else make_grid(features, config, scale_range)
    s_min, s_max = scale_range
    scales = np.geomspace(s_min, s_max, config.scales) if config.scales > 1 else \
        np.array([np.sqrt(s_min * s_max)])
    st, sc = _box_scores(grid, part, scales)
    dphi = np.pi / len(grid.angles)
    keep = _cell_nms(st, sc, 2 * grid.stride, dphi, np.pi,
                     preselect=40 * config.rescore, limit=config.rescore)
    cand = st[keep]
    if len(cand) == 0:   # no foreground at all: a neutral centre state
        H, W = features.shape
        cand = np.array([[W / 2, H / 2, 0.0, np.sqrt(s_min * s_max), 1.0]])
    # both axis directions (proximal/distal are not told apart by a silhouette box)
    flip = cand.copy()
    flip[:, 2] = np.mod(flip[:, 2] + np.pi, 2 * np.pi)
    cand = np.concatenate([cand, flip])
    cand[:, 2] = np.mod(cand[:, 2] + np.pi, 2 * np.pi) - np.pi    # phi in [-pi, pi)
    exact = part_log_likelihood(features, cand, part, colour_model=colour_model)
    cell = max(config.nms_px, config.nms_fraction * float(np.median(cand[:, 3])) *
               PART_LENGTHS[part])
    order = _cell_nms(cand, exact, cell, 2 * dphi, 2 * np.pi)
    if len(order) < n_keep:   # too few distinct states: fill with the next best
        rest = np.setdiff1d(np.argsort(-exact, kind="stable"), order, assume_unique=True)
        order = np.concatenate([order, rest])
        order = np.resize(order, n_keep) if len(order) < n_keep else order
    order = order[:n_keep]
    order = order[np.argsort(-exact[order], kind="stable")]
    return cand[order], exact[order]


# ------------------------------------------------------------------ scale
def scale_range(fg: np.ndarray, camera: Camera, margin: float = 0.3,
                fg_min: float = 0.5) -> tuple[float, float]:
    """Plausible scales s (px per metre) of the person's parts, from the ground plane.

    The person stands on the ground plane y = 0 (world Y up). The lowest foreground
    pixel (the feet) back-projects to a ray; its intersection with y = 0 is the
    ground contact and its camera depth z gives s0 = fy / z (the parts are roughly at
    the feet's depth). The range is [s0 / (1 + margin), s0 (1 + margin)] (±30% by
    default: a jump, a wrong lowest pixel, depth across the body). The person's
    height is not assumed. Fallbacks, when there is no foreground or the ray misses the
    ground: the depth of the ground point seen at the image's bottom-centre row, or
    else 5 m.

    Parameters
    ----------
    fg : ndarray of shape (H, W)
    camera : Camera
    margin : float
    fg_min : float

    Returns
    -------
    (s_min, s_max) : tuple of float
    """
    H, W = fg.shape
    ys, xs = np.nonzero(fg > fg_min)
    if len(ys) >= 10:
        # the largest blob's bottom (robust: the 99.5th percentile row of that blob)
        n, lab, stats, _ = cv2.connectedComponentsWithStats((fg > fg_min).astype(np.uint8))
        big = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA])) if n > 1 else 0
        by, bx = np.nonzero(lab == big)
        v = float(np.percentile(by, 99.5))
        u = float(np.median(bx[by >= v - 3]))
    else:
        u, v = W / 2, H - 1.0
    z = _ground_depth(camera, u, v)
    if z is None:
        z = _ground_depth(camera, W / 2, H - 1.0) or 5.0
    s0 = camera.K[1, 1] / z
    return s0 / (1 + margin), s0 * (1 + margin)


def _ground_depth(camera: Camera, u: float, v: float) -> float | None:
    """Camera depth z of the ground point (y = 0) seen at pixel (u, v), or None."""
    xn = camera.normalised(np.array([u, v]))
    ray_c = np.array([xn[0], xn[1], 1.0])
    ray_w = camera.R.T @ ray_c
    C = camera.centre
    if abs(ray_w[1]) < 1e-9:
        return None
    lam = -C[1] / ray_w[1]     # C + lam ray on y = 0; lam is the camera depth z
    if not np.isfinite(lam) or lam <= 0.3 or lam > 200:
        return None
    return float(lam)


# ------------------------------------------------------------------ per frame
def proposals_from_features(features: Features, camera: Camera,
                            config: ProposalConfig = ProposalConfig(),
                            colour_model: ColourModel | None = None
                            ) -> tuple[np.ndarray, np.ndarray]:
    """Proposals of all ten parts from a frame's features.

    Returns
    -------
    states : ndarray (10, n_keep, 5);  scores : ndarray (10, n_keep)
    """
    rng = scale_range(features.fg, camera, config.scale_margin, config.fg_min)
    grid = make_grid(features, config, rng)
    states = np.empty((N_PARTS, config.n_keep, 5))
    scores = np.empty((N_PARTS, config.n_keep))
    done = {}    # parts of the same shape (left and right limbs) have the same proposals
    for p in range(N_PARTS):
        key = (PART_LENGTHS[p], tuple(PART_RADII[p])) if colour_model is None else p
        if key not in done:
            done[key] = propose(features, p, config.n_keep, grid, rng, colour_model, config)
        states[p], scores[p] = done[key]
    return states, scores


def proposals_for_frame(frame: np.ndarray, background: np.ndarray, camera: Camera,
                        config: ProposalConfig = ProposalConfig(),
                        colour_model: ColourModel | None = None
                        ) -> tuple[np.ndarray, np.ndarray]:
    """The 100 proposals of each of the ten parts in one BGR frame (§4.1).

    Parameters
    ----------
    frame, background : ndarray of shape (H, W, 3), uint8
    camera : Camera
    config : ProposalConfig
    colour_model : ColourModel, optional

    Returns
    -------
    states : ndarray of shape (10, n_keep, 5)
    scores : ndarray of shape (10, n_keep)
    """
    return proposals_from_features(compute_features(frame, background), camera, config,
                                   colour_model)
