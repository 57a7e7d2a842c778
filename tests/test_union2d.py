"""The whole-body silhouette likelihood of a 2D configuration (against a brute-force
pixel count; overlaps count once) and the local search under it."""
import cv2
import numpy as np
import pytest

from stages import limbs2d, union2d
from stages.body.camera import orbit_camera
from stages.body.skeleton import MARKER_INDEX
from stages.body.state2d import (markers2d_from_states, part_corners, part_corners_of,
                                 states_from_pose)
from stages.features import features_from_fg
from stages.lift3d import ViewSampling
from stages.mocap import clip_path, read_clip
from stages.nbp2d import kinematic_pairwise
from stages.proposals import KAPPA

H, W = 240, 320


def silhouette(X: np.ndarray) -> np.ndarray:
    """A binary foreground map (H, W) of the union of a configuration's trapezoids."""
    fg = np.zeros((H, W), np.float32)
    for poly in part_corners(X):
        cv2.fillConvexPoly(fg, np.round(poly).astype(np.int32), 1.0)
    return fg


def brute_force_union(features, X: np.ndarray) -> float:
    """sum of l over every pixel centre inside any trapezoid (point-in-polygon), / KAPPA."""
    ys, xs = np.mgrid[0:H, 0:W]
    pts = np.stack([xs.ravel(), ys.ravel()], -1).astype(np.float32)
    inside = np.zeros(len(pts), bool)
    for poly in part_corners(X):
        c = poly.astype(np.float32).reshape(-1, 1, 2)
        inside |= np.array([cv2.pointPolygonTest(c, tuple(map(float, p)), False) >= 0
                            for p in pts])
    return float(features.log_ratio.ravel()[inside].sum()) / KAPPA


@pytest.fixture(scope="module")
def scene():
    """A walking pose seen side-on: its true 2D configuration and the limb model."""
    walk = read_clip(clip_path("humanoid3d_walk"), name="w").Y
    model = limbs2d.fit_limb_model(walk, limbs2d.LimbTraining(
        views=ViewSampling(views_per_pose=24), components=2))
    t = 0                                              # legs apart, seen side-on
    cam = orbit_camera(walk[t, :3], azimuth_deg=90.0, elevation_deg=10.0, distance=4.0,
                       width=W, height=H, focal=400.0)
    X = states_from_pose(walk[t:t + 1], cam)[0]
    view = int(limbs2d.view_indices(walk[t:t + 1], cam.centre[None])[0])
    return model, X, view


def test_union_matches_a_brute_force_pixel_count(scene):
    _, X, _ = scene
    rng = np.random.default_rng(0)
    feats = features_from_fg(rng.uniform(0.6, 1, (H, W)))    # l > 0: no cancellation
    got = union2d.union_log_likelihood(feats, X)
    want = brute_force_union(feats, X)
    assert got == pytest.approx(want, rel=0.03)      # boundary pixels may differ


def test_overlapping_parts_count_once(scene):
    _, X, _ = scene
    feats = features_from_fg(silhouette(X))
    true = union2d.union_log_likelihood(feats, X)
    assert true > 0
    # both legs on the left leg: the right leg's silhouette is left unexplained
    stacked = X.copy()
    stacked[[8, 9]] = X[[6, 7]]
    assert union2d.union_log_likelihood(feats, stacked) < true - 5
    # and a duplicate of a part adds nothing: the union of X with X is X
    assert union2d.union_log_likelihood(feats, X[list(range(10))]) == pytest.approx(true)


def test_local_search_raises_the_score_and_finds_the_leg(scene):
    model, X, view = scene
    feats = features_from_fg(silhouette(X))
    start = X.copy()
    start[8, :2] += [8.0, -6.0]                      # the right thigh off its place
    start[9, 2] += 0.7                               # and the shin swung away
    s0 = union2d.configuration_score(model, view, start, feats, 2.0)
    Xr, s = union2d.refine_configuration(model, view, start, feats, 2.0,
                                         np.random.default_rng(0), sweeps=12)
    assert s > s0
    assert s == pytest.approx(union2d.configuration_score(model, view, Xr, feats, 2.0))
    leg = [MARKER_INDEX[n] for n in ("right_knee", "right_ankle")]
    err = lambda Y: np.linalg.norm(markers2d_from_states(Y)[leg] -
                                   markers2d_from_states(X)[leg], axis=-1).mean()
    assert err(start) > 8
    assert err(Xr) < 0.4 * err(start), (err(start), err(Xr))


def _candidates(X: np.ndarray, rng: np.random.Generator, n: int = 6) -> list:
    """Per part: its true state and n - 1 decoys (jittered copies of other parts'
    states, as proposals of one part often lie on another limb)."""
    out = []
    for p in range(10):
        others = X[rng.choice([q for q in range(10) if q != p], n - 1)].copy()
        others[:, :2] += rng.normal(0, 2.0, (n - 1, 2))
        others[:, 3] = X[p, 3]
        out.append(np.vstack([X[p], others]))
    return out


def test_best_block_is_the_brute_force_optimum_of_the_block_objective(scene):
    model, X, view = scene
    rng = np.random.default_rng(1)
    feats = features_from_fg(silhouette(X))
    cands = _candidates(X, rng)
    pw = kinematic_pairwise(model, view, cands)
    start = np.stack([c[1] for c in cands])           # every part on a decoy
    grids = union2d.candidate_grids(feats, cands)
    block = (6, 7)
    others = [q for q in range(10) if q not in block]
    cond = lambda a, b, xa, xb: float(model.conditional(view, a, b).log_density(
        xa[None], xb[None])[0, 0])
    cov = lambda p, c: float(2.0 * union2d._new_coverage(
        feats, c[None], p, start[others], others, grids[p].size_on)[0])
    best, value = None, -np.inf                       # enumerate all pairs
    for ci in cands[6]:
        for cj in cands[7]:
            v = cov(6, ci) + cov(7, cj) + cond(0, 6, start[0], ci) + cond(6, 7, ci, cj)
            if v > value:
                best, value = np.stack([ci, cj]), v
    current = (cov(6, start[6]) + cov(7, start[7]) + cond(0, 6, start[0], start[6])
               + cond(6, 7, start[6], start[7]))
    got, gain = union2d._best_block(model, view, cands, pw, start, block, feats, 2.0,
                                    grids)
    np.testing.assert_allclose(got, best)
    assert gain == pytest.approx(value - current, abs=1e-6)


def test_block_ascent_moves_a_stacked_limb_onto_the_free_silhouette(scene):
    model, X, view = scene
    rng = np.random.default_rng(2)
    feats = features_from_fg(silhouette(X))
    cands = _candidates(X, rng)
    start = X.copy()
    start[[8, 9]] = X[[6, 7]]                         # both legs on the left leg
    for p in (8, 9):                                  # (a candidate of the right leg)
        cands[p][1] = X[p - 2]
    pw = kinematic_pairwise(model, view, cands)
    s0 = union2d.configuration_score(model, view, start, feats, 2.0)
    got, s = union2d.union_block_map(model, view, cands, pw, start, feats, 2.0)
    assert s > s0 + 5
    assert s == pytest.approx(union2d.configuration_score(model, view, got, feats, 2.0))
    np.testing.assert_allclose(got[[8, 9]], X[[8, 9]])


def test_limb_pair_move_undoes_legs_exchanged(scene):
    """Left and right legs exchanged: moving either leg alone onto the other's place
    gains no silhouette, so the single-limb blocks cannot undo it; moving both together
    (union2d._best_limb_pair) does."""
    model, X, view = scene
    feats = features_from_fg(silhouette(X))
    start = X.copy()
    start[[6, 7, 8, 9]] = X[[8, 9, 6, 7]]
    cands = _candidates(X, np.random.default_rng(3))
    for p in (6, 7, 8, 9):                            # the exchanged states are candidates
        cands[p][1] = start[p]
    pw = kinematic_pairwise(model, view, cands)
    true = union2d.configuration_score(model, view, X, feats, 2.0)
    single, s1 = union2d.union_block_map(model, view, cands, pw, start, feats, 2.0)
    assert s1 < true - 5                              # the premise: single moves are stuck
    got, s = union2d.union_block_map(model, view, cands, pw, start, feats, 2.0, pairs=True)
    np.testing.assert_allclose(got[6:], X[6:])
    assert s == pytest.approx(true)


def test_torso_restart_leaves_a_wrong_person(scene):
    """A start on a second, armless figure 110 px away: every block move alone breaks
    the conditionals to the rest, so the ascent stays there; restarting from the
    likeliest torso candidate (union2d.union_block_search) finds the whole person."""
    model, X, view = scene
    other = X.copy()
    other[:, 0] += 110
    fg = silhouette(X)
    for p in (0, 1, 6, 7, 8, 9):                      # the second figure has no arms
        cv2.fillConvexPoly(fg, np.round(part_corners(other)[p]).astype(np.int32), 1.0)
    feats = features_from_fg(fg)
    cands = _candidates(X, np.random.default_rng(4))
    for p in range(10):
        cands[p][1] = other[p]
    pw = kinematic_pairwise(model, view, cands)
    torso_phi = np.zeros(len(cands[0]))
    torso_phi[0] = 1.0                                # the true torso, likeliest
    stuck, s0 = union2d.union_block_map(model, view, cands, pw, other, feats, 2.0,
                                        pairs=True)
    np.testing.assert_allclose(stuck, other)          # the premise
    got, s = union2d.union_block_search(model, view, cands, torso_phi, pw, other, feats,
                                        2.0, pairs=True, torso_starts=1)
    np.testing.assert_allclose(got, X)
    assert s > s0 + 50
    # no restart: the ascent from the start alone
    same, s_same = union2d.union_block_search(model, view, cands, torso_phi, pw, other,
                                              feats, 2.0, pairs=True, torso_starts=0)
    np.testing.assert_allclose(same, other)


def _greedy_one_by_one(current, upper, lower, order, sep, k):
    """The placements' selection written as the plain sequential loop."""
    kept, centres = [], [current]
    for i in order:
        c = np.concatenate([upper[i], lower[i]])
        d = np.array(centres) - c
        if np.all(np.maximum(np.sum(d[:, :2] ** 2, 1), np.sum(d[:, 2:] ** 2, 1)) > sep ** 2):
            kept.append(int(i))
            centres.append(c)
            if len(kept) == k:
                break
    return kept


def test_distinct_placements_is_the_sequential_greedy_selection():
    rng = np.random.default_rng(0)
    for trial in range(200):
        n = int(rng.integers(1, 60))
        upper, lower = rng.uniform(0, 40, (n, 2)), rng.uniform(0, 40, (n, 2))
        current = rng.uniform(0, 40, 4)
        order = rng.permutation(n)[:int(rng.integers(1, n + 1))]
        sep, k = float(rng.uniform(1, 15)), int(rng.integers(1, 12))
        assert union2d._distinct_placements(current, upper, lower, order, sep, k) == \
            _greedy_one_by_one(current, upper, lower, order, sep, k)


def test_limb_pair_gain_is_the_brute_force_best_of_the_pair_table(scene):
    """_best_limb_pair's move and gain against an enumeration of every pair of the two
    limbs' hypotheses: the second limb's free pixels under the first one, point by
    point with a point-in-polygon test, taken off their sum."""
    model, X, view = scene
    rng = np.random.default_rng(4)
    feats = features_from_fg(silhouette(X))
    start = X.copy()
    start[[6, 7, 8, 9]] = X[[8, 9, 6, 7]]                # legs exchanged
    cands = _candidates(X, rng)
    for p in (6, 7, 8, 9):
        cands[p][1] = start[p]
    pw = kinematic_pairwise(model, view, cands)
    grids = union2d.candidate_grids(feats, cands)
    l1, l2 = (6, 7), (8, 9)
    others = [q for q in range(10) if q not in l1 + l2]
    mask = union2d._others_mask(feats, start, others)
    S1, s1, _ = union2d._limb_hypotheses(model, view, cands, pw, start, l1, others, mask,
                                         feats, 2.0, grids, 12)
    S2, s2, free2 = union2d._limb_hypotheses(model, view, cands, pw, start, l2, others,
                                             mask, feats, 2.0, grids, 12)
    total, lost_any = np.empty((len(S1), len(S2))), False
    for a in range(len(S1)):
        polys = part_corners_of(S1[a], np.array(l1))   # limb 1's trapezoids at a (2, 4, 2)
        for b in range(len(S2)):
            lost = 0.0
            for pts, g in free2:
                for q in np.flatnonzero(g[b]):
                    if any(cv2.pointPolygonTest(poly.astype(np.float32).reshape(-1, 1, 2),
                                                tuple(map(float, pts[b, q])), False) >= 0
                           for poly in polys):
                        lost += g[b, q]
            total[a, b] = s1[a] + s2[b] - lost
            lost_any |= lost != 0
    assert len(S1) > 2 and len(S2) > 2 and np.ptp(total) > 1 and lost_any
    states, gain = union2d._best_limb_pair(model, view, cands, pw, start, (l1, l2), feats,
                                           2.0, grids)
    a, b = np.unravel_index(np.argmax(total), total.shape)
    np.testing.assert_allclose(states, np.vstack([S1[a], S2[b]]))
    assert gain == pytest.approx(total[a, b] - total[0, 0], rel=1e-6, abs=1e-6)
