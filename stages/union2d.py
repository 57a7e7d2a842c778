"""The whole-body silhouette likelihood of a 2D configuration, and a local search under it.

The local likelihoods phi(I | X_i) of §4.2 score each part on its own pixels, so two
parts can claim the same limb (both legs on one leg) and leave the rest of the
silhouette unexplained: such configurations can score above the true one (on a render
of a train clip they did in 35-42% of frames). Under the same pixel independence, with
every pixel that the body does not cover explained by the background, the image
log-likelihood of a whole configuration X is, up to a constant,

    log p(I | X) = 1/KAPPA  sum_{x in U(X)} l(x),     U(X) = the union of the parts,
    l(x) = log p_fg(x) / (1 - p_fg(x))   (bounded: features.EPS),

where a pixel counts once however many parts cover it, foreground left uncovered
costs its log ratio, and background covered costs too. With the kinematic
conditionals this gives the configuration score

    J(X | V) = sum_(i,j) log psi^K_ij(X_j | X_i, V) + log p(V) + w log p(I | X),

under which the true pose outscored every configuration the 2D stage found, in every
frame of that render. :func:`refine_configuration` climbs J from a candidate.
"""
from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import cv2
import numpy as np

from .ascent import block_ascent
from .body.skeleton import N_PARTS, PART_LENGTHS, PART_RADII
from .body.state2d import part_corners, part_corners_of
from .features import LOG_RATIO_MIN, Features
from .limbs2d import KINEMATIC_EDGES, LimbModel, log_jacobian, wrap_angle
from .nbp import tree_max_product
from .proposals import (KAPPA, bilinear, inside_trapezoids, part_frame_points,
                        region_areas)

#: Initial step sizes of the local search per state dimension (u, v px; phi rad;
#: relative scale; foreshortening), halved every 4 sweeps.
STEPS = np.array([4.0, 4.0, 0.15, 0.05, 0.1])
#: Spacing (px) of the points that stand for a part's pixels in the local search.
DENSE_PX = 3.0


def union_log_likelihood(features: Features, X: np.ndarray) -> float:
    """log p(I | X) = sum of l over the pixels (centres) inside any of the parts'
    trapezoids, / KAPPA.

    Parameters
    ----------
    features : Features (its ``log_ratio`` l, shape (H, W))
    X : ndarray of shape (10, 5)

    Returns
    -------
    float
    """
    H, W = features.shape
    X = np.asarray(X, float)
    corners = part_corners(X)                                             # (10, 4, 2)
    if not np.all(np.isfinite(corners)):     # a part without a state: no union box
        return 0.0
    lo = np.clip(np.floor(corners.min(1)).astype(int), 0, [W, H])        # (10, 2) x, y
    hi = np.clip(np.ceil(corners.max(1)).astype(int) + 1, 0, [W, H])
    x0, y0 = lo.min(0)
    x1, y1 = hi.max(0)
    if x1 <= x0 or y1 <= y0:
        return 0.0
    # the pixel centres of the parts' bounding box, each tested against the parts whose
    # own bounding box holds it (a trapezoid lies within its corners' box)
    inside = np.zeros((y1 - y0, x1 - x0), bool)
    for p, ((a0, b0), (a1, b1)) in enumerate(zip(lo, hi)):
        if a1 > a0 and b1 > b0:
            ys, xs = np.mgrid[b0:b1, a0:a1]
            pts = np.stack([xs.ravel(), ys.ravel()], axis=-1).astype(float)[None]
            inside[b0 - y0:b1 - y0, a0 - x0:a1 - x0] |= inside_trapezoids(
                pts, X[p:p + 1], [p])[0].reshape(b1 - b0, a1 - a0)
    return float(features.log_ratio[y0:y1, x0:x1][inside].sum()) / KAPPA


def kinematic_score(model: LimbModel, view: int, X: np.ndarray) -> float:
    """sum of log psi^K(X_j | X_i, V) over the kinematic edges, plus log p(V)."""
    s = sum(float(model.conditional(view, a, b).log_density(X[a:a + 1], X[b:b + 1])[0, 0])
            for a, b in KINEMATIC_EDGES)
    return s + float(np.log(model.view_prior[view]))


def configuration_score(model: LimbModel, view: int, X: np.ndarray, features: Features,
                        weight: float) -> float:
    """J(X | V): the kinematic score plus ``weight`` x the union likelihood."""
    return kinematic_score(model, view, X) + weight * union_log_likelihood(features, X)


def _inside_values(features: Features, C: np.ndarray, part: int,
                   spacing_px: float = DENSE_PX, size_on: np.ndarray | None = None) -> tuple:
    """A regular grid of points over the trapezoids of part states C (m, 5), about
    ``spacing_px`` apart (the same grid for every state, sized on ``size_on`` (5,), by
    default the first state): their positions (m, Q, 2), their l (m, Q), and the area
    each point stands for (m,)."""
    pts, area = _inside_grid(C, part, spacing_px, size_on)
    return pts, _lookup(features, pts), area


def _inside_grid(C: np.ndarray, part: int, spacing_px: float = DENSE_PX,
                 size_on: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The grid of :func:`_inside_values` without the reads of l: the points (m, Q, 2)
    and the area each stands for (m,)."""
    c0 = C[0] if size_on is None else size_on
    length = c0[3] * c0[4] * PART_LENGTHS[part]
    n_a = max(2, int(np.ceil(length / spacing_px)))
    n_c = max(2, int(np.ceil(2 * c0[3] * PART_RADII[part].max() / spacing_px)))
    t, w = _unit_grid(n_a, n_c)                                               # (Q,)
    half = (0.5 * C[:, 3] * C[:, 4] * PART_LENGTHS[part])[:, None]
    r0, r1 = C[:, 3:4] * PART_RADII[part, 0], C[:, 3:4] * PART_RADII[part, 1]
    r = r0 + (r1 - r0) * (t + 1) / 2                                          # (m, Q)
    pts = part_frame_points(C, t * half, w * r)                               # (m, Q, 2)
    return pts, region_areas(C, part)[0] / len(t)


@lru_cache(maxsize=None)
def _unit_grid(n_a: int, n_c: int) -> tuple[np.ndarray, np.ndarray]:
    """The cell centres of an n_a x n_c grid over [-1, 1]^2: along the axis t and
    across it w, each of shape (n_a n_c,), t-major (made once per size; read-only)."""
    t = ((np.arange(n_a) + 0.5) / n_a * 2 - 1)[:, None].repeat(n_c, 1).ravel()
    w = ((np.arange(n_c) + 0.5) / n_c * 2 - 1)[None, :].repeat(n_a, 0).ravel()
    t.flags.writeable = w.flags.writeable = False
    return t, w


def _paint(mask: np.ndarray, X: np.ndarray, parts) -> np.ndarray:
    """Paint the trapezoids of part states X (k, 5) (parts ``parts``) into ``mask``."""
    for P in _fixed_point(part_corners_of(X, np.asarray(parts, int))):
        cv2.fillConvexPoly(mask, P, 1, shift=4)
    return mask


def _fixed_point(corners: np.ndarray) -> np.ndarray:
    """Trapezoid corners (..., 4, 2) px as OpenCV's fixed point with 4 fractional bits
    (``shift=4``), int32."""
    return np.round(corners * 16).astype(np.int32)


def _pixels(pts: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """The pixel each point (..., 2) falls on, as a flat index into an image of
    ``shape`` (0 for points off the image), and whether it is on the image."""
    ij = np.round(pts).astype(int)
    H, W = shape
    x, y = ij[..., 0], ij[..., 1]
    ok = (x >= 0) & (x < W) & (y >= 0) & (y < H)
    return np.where(ok, y * W + x, 0), ok


def _covered(mask: np.ndarray, pixels: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Whether points fall on painted pixels of ``mask`` (off-image: no), from their
    :func:`_pixels` (a candidate grid's are made once per frame). Every point reads a
    pixel and the off-image ones are then masked out: a gather, not a boolean
    compaction."""
    flat, ok = pixels
    return ok & (mask.ravel()[flat] > 0)


def _new_coverage(features: Features, C: np.ndarray, part: int, others: np.ndarray,
                  other_parts: list, size_on: np.ndarray | None = None) -> np.ndarray:
    """sum of l over the pixels of part ``part`` at states C (m, 5) that no other part
    (states ``others`` (k, 5)) covers, / KAPPA: the change of the union likelihood
    when the part is placed at C, by a grid of points over it (sized on ``size_on``,
    as :func:`_inside_values`). Shape (m,)."""
    mask = _paint(np.zeros(features.shape, np.uint8), others, other_parts)
    return _free_sum(mask, *_inside_values(features, C, part, size_on=size_on))


def _free_sum(mask: np.ndarray, pts: np.ndarray, l: np.ndarray, area: np.ndarray,
              pixels: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """sum of l x area over the grid points (m, Q, 2) that ``mask`` leaves free, /
    KAPPA, shape (m,) (``pixels``: the points' :func:`_pixels`, if made already)."""
    pixels = _pixels(pts, mask.shape) if pixels is None else pixels
    return area * np.sum(l * ~_covered(mask, pixels), axis=1) / KAPPA


class CandidateGrid(NamedTuple):
    """The coverage grids of one part's candidates (:func:`_inside_values`), made once
    per frame: the state they are sized on (5,) (the longest candidate in the image, so
    that no candidate's grid is coarser than ``DENSE_PX``), their points (n, Q, 2), l
    at them (n, Q), the area each point stands for (n,), and the points' pixels
    (:func:`_pixels`: flat indices and on-image flags, each (n, Q))."""

    size_on: np.ndarray
    pts: np.ndarray
    l: np.ndarray
    area: np.ndarray
    pixels: tuple[np.ndarray, np.ndarray]


def candidate_grids(features: Features, candidates: list) -> list:
    """Per part, the :class:`CandidateGrid` of its candidates (n_i, 5)."""
    out = []
    for p, C in enumerate(candidates):
        size_on = C[np.argmax(C[:, 3] * C[:, 4])]
        pts, l, area = _inside_values(features, C, p, size_on=size_on)
        out.append(CandidateGrid(size_on, pts, l, area, _pixels(pts, features.shape)))
    return out


def _union_points(features: Features, X: np.ndarray) -> tuple:
    """Grids of points over the parts of one configuration X (10, 5), each flagged
    whether it is the first to cover its pixel (not on an earlier part): positions
    (Q, 2), flags (Q,), and the area each stands for (Q,). Summing l x area over the
    flagged points is the union likelihood x KAPPA."""
    mask = np.zeros(features.shape, np.uint8)
    corners = _fixed_point(part_corners(X))       # every part's, as _paint makes them
    pts, free, area = [], [], []
    for p in range(N_PARTS):
        q, a = _inside_grid(X[p:p + 1], p)
        pts.append(q[0])
        free.append(~_covered(mask, _pixels(q[0], mask.shape)))
        area.append(np.full(len(q[0]), a[0]))
        cv2.fillConvexPoly(mask, corners[p], 1, shift=4)
    return np.concatenate(pts), np.concatenate(free), np.concatenate(area)


def _lookup(features: Features, pts: np.ndarray) -> np.ndarray:
    """Bilinear l at points (n, Q, 2) -> (n, Q); off the image: background's bound."""
    return bilinear(features.log_ratio, pts, LOG_RATIO_MIN).astype(np.float64)


#: The blocks of :func:`union_block_map`: each limb (upper part, then lower), the head,
#: the torso.
UNION_BLOCKS = ((2, 3), (4, 5), (6, 7), (8, 9), (1,), (0,))


def union_block_map(model: LimbModel, view: int, candidates: list, pairwise: dict,
                    X0: np.ndarray, features: Features, weight: float,
                    sweeps: int = 3, pairs: bool = False,
                    grids: list | None = None) -> tuple[np.ndarray, float]:
    """A better configuration over discrete part candidates under the union score J,
    by block coordinate ascent.

    J is not a sum over the tree's edges (a pixel counts once, whichever parts cover
    it), but with all parts outside a block B held fixed it is, over B's parts, up to
    their overlap with each other: for a limb B = (upper i, lower j) attached to the
    torso t,

        J(c_i, c_j) = w cov(c_i | X_-B) + w cov(c_j | X_-B)
                      + log psi^K(c_i | X_t) + log psi^K(c_j | c_i) + const,

    with cov(c | X_-B) the silhouette log ratio that candidate c newly covers
    (:func:`_new_coverage`), maximised exactly over all candidate pairs. Unlike the
    joint MAP under the per-part likelihoods (two parts may claim one limb there), a
    limb's pixels already covered by another part gain nothing, and free silhouette
    pulls a whole limb onto it. Blocks are visited in turn (UNION_BLOCKS), with
    ``pairs`` then both arms and both legs together (:func:`_best_limb_pair`, for two
    limbs on one and left and right exchanged), until none moves or ``sweeps`` sweeps
    are done.

    Parameters
    ----------
    candidates : 10 arrays, part i's of shape (n_i, 5)
    pairwise : {(i, j): ndarray (n_i, n_j)} log psi^K between the candidates of the
        kinematic edges (:func:`stages.nbp2d.kinematic_pairwise`)
    X0 : ndarray of shape (10, 5), the starting configuration
    grids : the candidates' :func:`candidate_grids`, if already made

    Returns
    -------
    X : ndarray (10, 5);  score : float (:func:`configuration_score` of X)
    """
    X = np.array(X0, float)
    grids = candidate_grids(features, candidates) if grids is None else grids

    def improve(block: tuple) -> bool:
        if block in LIMB_PAIRS:
            best_move, parts = _best_limb_pair, block[0] + block[1]
        else:
            best_move, parts = _best_block, block
        states, gain = best_move(model, view, candidates, pairwise, X, block, features,
                                 weight, grids)
        if gain > 1e-6:
            X[list(parts)] = states
        return gain > 1e-6

    block_ascent(UNION_BLOCKS + (LIMB_PAIRS if pairs else ()), sweeps, improve)
    return X, configuration_score(model, view, X, features, weight)


def union_block_search(model: LimbModel, view: int, candidates: list,
                       torso_log_phi: np.ndarray, pairwise: dict, X0: np.ndarray,
                       features: Features, weight: float, sweeps: int = 3,
                       pairs: bool = False, torso_starts: int = 0) -> tuple[np.ndarray, float]:
    """:func:`union_block_map` from X0 and from X0 with its torso replaced by each of
    the ``torso_starts`` most likely torso candidates (by ``torso_log_phi`` (n_0,),
    log phi at ``candidates[0]``) lying at least 0.1 m (at their scale) from X0's and
    each other's: a wrong torso holds every limb's conditional wrong, and no block
    move alone leaves it. The configuration of the highest J is returned."""
    grids = candidate_grids(features, candidates)
    best = union_block_map(model, view, candidates, pairwise, X0, features, weight,
                           sweeps, pairs, grids)
    torsos = [X0[0]]
    for i in np.argsort(-torso_log_phi):
        if len(torsos) > torso_starts:
            break
        c = candidates[0][i]
        if all(np.hypot(*(c[:2] - t[:2])) > 0.1 * c[3] for t in torsos):
            torsos.append(c)
            Xs = np.array(X0, float)
            Xs[0] = c
            found = union_block_map(model, view, candidates, pairwise, Xs, features,
                                    weight, sweeps, pairs, grids)
            if found[1] > best[1]:
                best = found
    return best


def _add_edge_terms(u: np.ndarray, model: LimbModel, view: int, X: np.ndarray,
                    others: list, p: int, C: np.ndarray) -> np.ndarray:
    """u (m,) plus the conditionals of part p's edges to the parts ``others`` of X, at
    p's states C (m, 5)."""
    for a, b in KINEMATIC_EDGES:
        if b == p and a in others:
            u = u + model.conditional(view, a, b).log_density(X[a:a + 1], C)[0]
        elif a == p and b in others:
            u = u + model.conditional(view, a, b).log_density(C, X[b:b + 1])[:, 0]
    return u


def _others_mask(features: Features, X: np.ndarray, others: list) -> np.ndarray:
    """The pixels (H, W) that the parts ``others`` of X cover: what a block move's
    parts cannot newly cover (painted once per move, shared by its parts)."""
    return _paint(np.zeros(features.shape, np.uint8), X[others], others)


def _current_grid(features: Features, X: np.ndarray, p: int, grid: CandidateGrid) -> tuple:
    """The coverage grid (points (1, Q, 2), l (1, Q), area (1,)) of part p's current
    state X[p], sized as its candidates' ``grid``."""
    return _inside_values(features, X[p:p + 1], p, size_on=grid.size_on)


def _block_unary(model: LimbModel, view: int, weight: float, X: np.ndarray,
                 others: list, mask: np.ndarray, p: int, candidates: np.ndarray,
                 grid: CandidateGrid, current: tuple) -> np.ndarray:
    """w cov(. | X_others) + the conditionals of part p's edges to parts in ``others``,
    at p's current state X[p] (row 0; its grid ``current``, :func:`_current_grid`) and at
    its candidates (n, 5) (grids ``grid``), shape (n + 1,): the unary of a block's part
    (see :func:`union_block_map`); ``mask``: the parts ``others``' pixels
    (:func:`_others_mask`)."""
    cov = np.concatenate([_free_sum(mask, *current),
                          _free_sum(mask, grid.pts, grid.l, grid.area, grid.pixels)])
    return _add_edge_terms(weight * cov, model, view, X, others, p,
                           np.vstack([X[p:p + 1], candidates]))


def _best_block(model: LimbModel, view: int, candidates: list, pairwise: dict,
                X: np.ndarray, block: tuple, features: Features, weight: float,
                grids: list) -> tuple[np.ndarray, float]:
    """The states (len(block), 5) of a block's parts (a chain, parent first) that
    maximise J with every other part of X (10, 5) held fixed (see
    :func:`union_block_map`; ``grids``: the candidates' :func:`candidate_grids`), and how
    much higher their J is than the block's current states'."""
    others = [q for q in range(N_PARTS) if q not in block]
    # each part's unary at its current state (row 0) and at its candidates, in one
    # evaluation (the other parts' coverage mask painted once for the block)
    mask = _others_mask(features, X, others)
    u = [_block_unary(model, view, weight, X, others, mask, p, candidates[p], grids[p],
                      _current_grid(features, X, p, grids[p])) for p in block]
    current = sum(float(up[0]) for up in u) + sum(
        float(model.conditional(view, a, b).log_density(X[a:a + 1], X[b:b + 1])[0, 0])
        for a, b in zip(block[:-1], block[1:]))
    # the block is a chain (parent first): exact max-product over its candidates
    chain = [(k - 1, k) for k in range(1, len(block))]
    idx, best = tree_max_product(chain, [up[1:] for up in u],
                                 lambda a, b: pairwise[(block[a], block[b])])
    return np.stack([candidates[p][i] for p, i in zip(block, idx)]), best - current


#: The pairs of limbs that :func:`union_block_map` also moves together: the arms, the legs.
LIMB_PAIRS = (((2, 3), (4, 5)), ((6, 7), (8, 9)))


def _distinct_placements(current: np.ndarray, upper: np.ndarray, lower: np.ndarray,
                         order: np.ndarray, sep: float, k: int) -> list[int]:
    """Up to k of the limb placements i (upper centre ``upper[i]``, lower centre
    ``lower[i]``: rows of (n, 2) arrays), taken greedily in ``order``: a placement is
    kept unless the ``current`` placement (its two centres, (4,)) or one kept before it
    has both centres within ``sep`` px of its own. Each kept placement blocks every
    placement near it in one step."""
    c = np.vstack([current[None], np.hstack([upper[order], lower[order]])])   # (M+1, 4)
    blocked, kept, a = np.zeros(len(c), bool), [], 0       # row 0: the current placement
    while True:
        d = c - c[a]
        blocked |= np.maximum(d[:, 0] ** 2 + d[:, 1] ** 2,
                              d[:, 2] ** 2 + d[:, 3] ** 2) <= sep ** 2
        free = np.flatnonzero(~blocked)
        if len(kept) == k or len(free) == 0:
            return [int(order[i - 1]) for i in kept]
        a = int(free[0])
        kept.append(a)


def _limb_hypotheses(model: LimbModel, view: int, candidates: list, pairwise: dict,
                     X: np.ndarray, limb: tuple, others: list, mask: np.ndarray,
                     features: Features, weight: float, grids: list, k: int) -> tuple:
    """Up to k distinct placements of a limb (upper i, lower j) over its candidates,
    with the parts ``others`` of X fixed and nothing else present: the current one
    first, then by the best chain score

        s(i) = u_i(c_i) + max_j [log psi^K(c_j | c_i) + u_j(c_j)]

    (:func:`_block_unary`; ``mask``: the parts ``others``' pixels), skipping placements
    whose upper and lower centres both lie within 0.1 m (at the torso's scale) of one
    already kept. The kept ones are then scored with the lower part's pixels under the
    upper part counted once.

    Returns
    -------
    states : ndarray (n, 2, 5);  scores : ndarray (n,), the conditionals of the limb's
    edges plus w cov(limb | X_others);  free : per part (upper, lower) its points
    (n, Q, 2) and each point's w l x area / KAPPA where it newly covers the silhouette
    (n, Q): what the other limb of a pair may take away
    """
    up, low = limb
    current = [_current_grid(features, X, p, grids[p]) for p in limb]
    u = [_block_unary(model, view, weight, X, others, mask, p, candidates[p], grids[p], c)
         for p, c in zip(limb, current)]
    tot = pairwise[(up, low)] + u[1][None, 1:]                      # (n_up, n_low)
    j = np.argmax(tot, axis=1)
    s = u[0][1:] + tot[np.arange(len(j)), j]
    kept = [(-1, -1)] + [(i, j[i]) for i in _distinct_placements(
        np.concatenate([X[up, :2], X[low, :2]]), candidates[up][:, :2],
        candidates[low][j, :2], np.argsort(-s)[:20 * k], 0.1 * X[0, 3], k - 1)]
    S = np.stack([np.stack([X[up] if i < 0 else candidates[up][i],
                            X[low] if jj < 0 else candidates[low][jj]])
                  for i, jj in kept])                                  # (n, 2, 5)
    free = []
    for n, p in enumerate(limb):
        # the current state's grid, then the kept candidates' as made once per frame
        rows = [i if n == 0 else jj for i, jj in kept][1:]
        g = grids[p]
        pts, l, area = (np.concatenate([c, x[rows]])
                        for c, x in zip(current[n], (g.pts, g.l, g.area)))
        pixels = tuple(np.concatenate([c, x[rows]])
                       for c, x in zip(_pixels(current[n][0], mask.shape), g.pixels))
        ok = ~_covered(mask, pixels)
        if n == 1:                                     # not under the limb's upper part
            ok &= ~inside_trapezoids(pts, S[:, :1], [up])
        free.append((pts, weight * l * area[:, None] * ok / KAPPA))
    kin = _add_edge_terms(np.zeros(len(S)), model, view, X, others, up, S[:, 0])
    kin = kin + np.diagonal(model.conditional(view, up, low).log_density(S[:, 0], S[:, 1]))
    return S, kin + sum(g.sum(1) for _, g in free), free


def _best_limb_pair(model: LimbModel, view: int, candidates: list, pairwise: dict,
                    X: np.ndarray, pair: tuple, features: Features, weight: float,
                    grids: list, k: int = 12) -> tuple[np.ndarray, float]:
    """Both limbs of a pair (arms or legs) moved together: the best combination of
    each one's :func:`_limb_hypotheses`, the second limb's pixels under the first one
    counted once. Single-limb moves cannot undo two limbs on one limb or left and
    right exchanged (moving either alone gains no silhouette). Returns the 4 states
    (upper, lower of the first limb, then the second's) and their gain in J over the
    current ones."""
    l1, l2 = pair
    others = [q for q in range(N_PARTS) if q not in l1 + l2]
    mask = _others_mask(features, X, others)           # the same for both limbs
    S1, s1, _ = _limb_hypotheses(model, view, candidates, pairwise, X, l1, others, mask,
                                 features, weight, grids, k)
    S2, s2, free2 = _limb_hypotheses(model, view, candidates, pairwise, X, l2, others,
                                      mask, features, weight, grids, k)
    lost = 0.0                 # (n1, n2): limb 2's free pixels under limb 1's placements
    for pts, g in free2:
        # only the points that newly cover something (g != 0) can lose it: those of
        # placement b, under placement a of limb 1, sum to lost[a, b] = (under G)[a, b]
        b, q = np.nonzero(g)
        under = inside_trapezoids(pts[b, q][None], S1, l1)              # (n1, nonzero)
        G = np.zeros((len(b), len(g)))
        G[np.arange(len(b)), b] = g[b, q]
        lost = lost + under @ G
    total = s1[:, None] + s2[None] - lost
    a, b = np.unravel_index(np.argmax(total), total.shape)
    return np.vstack([S1[a], S2[b]]), float(total[a, b] - total[0, 0])


def refine_configuration(model: LimbModel, view: int, X0: np.ndarray, features: Features,
                         weight: float, rng: np.random.Generator, sweeps: int = 12,
                         n_moves: int = 32) -> tuple[np.ndarray, float]:
    """Local ascent of :func:`configuration_score` from X0 (10, 5).

    Stochastic coordinate ascent: per sweep every part in turn tries ``n_moves``
    Gaussian moves around its state (step sizes STEPS, halved every 4 sweeps), scored
    by the conditionals of its kinematic edges with the neighbours held fixed and by
    ``weight`` x the silhouette it newly covers (:func:`_new_coverage`), and keeps the
    best if it is better; then the whole body tries common shifts and scalings about
    the torso. The result is rescored exactly; X0 is kept if it scores higher.

    Returns
    -------
    X : ndarray (10, 5);  score : float (:func:`configuration_score` of X)
    """
    X = np.array(X0, float)
    cond = {(a, b): model.conditional(view, a, b) for a, b in KINEMATIC_EDGES}
    nbrs = [[(a, b) for a, b in KINEMATIC_EDGES if p in (a, b)] for p in range(N_PARTS)]
    rest = [[q for q in range(N_PARTS) if q != p] for p in range(N_PARTS)]

    def local(p: int, C: np.ndarray) -> np.ndarray:
        out = weight * _new_coverage(features, C, p, X[rest[p]], rest[p])
        for a, b in nbrs[p]:
            out += (cond[(a, b)].log_density(X[a:a + 1], C)[0] if b == p else
                    cond[(a, b)].log_density(C, X[b:b + 1])[:, 0])
        return out

    for k in range(sweeps):
        step = STEPS * 0.5 ** (k // 4)
        for p in range(N_PARTS):
            C = np.vstack([X[p], X[p] + rng.standard_normal((n_moves, 5)) *
                           step * np.array([1, 1, 1, X[p, 3], 1])])
            C[:, 3] = np.maximum(C[:, 3], 1e-3)
            C[:, 4] = np.clip(C[:, 4], 0.05, 1.2)
            X[p] = C[int(np.argmax(local(p, C)))]
        # the whole body: a common shift (du, dv) and scaling about the torso's centre;
        # the relative states are unchanged, only the conditionals' Jacobians move
        # (a similarity moves the union with it: X's grid points, moved, are Y's)
        g = rng.standard_normal((n_moves, 3)) * np.array([step[0], step[1], step[3]])
        g[0] = 0.0
        c = X[0, :2]
        scale = np.exp(g[:, 2])
        Y = np.repeat(X[None], n_moves, 0)
        Y[..., :2] = c + (Y[..., :2] - c) * scale[:, None, None] + g[:, None, :2]
        Y[..., 3] *= scale[:, None]
        pts, free, area = _union_points(features, X)
        moved = c + (pts[None] - c) * scale[:, None, None] + g[:, None, :2]  # (n, Q, 2)
        union = (_lookup(features, moved) * (free * area)).sum(1) * scale ** 2 / KAPPA
        tot = weight * union + sum(log_jacobian(Y[:, a], Y[:, b]) for a, b in KINEMATIC_EDGES)
        X = Y[int(np.argmax(tot))]
    X[:, 2] = wrap_angle(X[:, 2])
    score = configuration_score(model, view, X, features, weight)
    score0 = configuration_score(model, view, X0, features, weight)
    return (X, score) if score >= score0 else (np.array(X0, float), score0)
