"""nbp2d: the view sequence against brute force, and a small run through the CLI."""
import dataclasses
import itertools
from functools import partial

import cv2
import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from conftest import render_clip

from monopose_cli.app import app
from stages.features import features_from_fg
from stages.limbs2d import DIRECTED_EDGES, KINEMATIC_EDGES, LimbModel
from stages.body.skeleton import MARKER_INDEX
from stages.nbp2d import (LABEL_HOLD, _likelihood, apply_exchanges, choose_views,
                          exchange_permutation, ground_points, heading_log_prior, joint_map,
                          label_log_prior, limb_exchanges)
from stages.proposals import part_log_likelihood

ROOT = __import__("pathlib").Path(__file__).resolve().parent.parent
runner = CliRunner()


def test_choose_views_is_the_brute_force_optimum():
    rng = np.random.default_rng(0)
    T, k, cost = 5, 3, 2.5
    views = rng.integers(0, 8, (T, k))
    scores = rng.normal(0, 3, (T, k))

    def total(path):
        s = sum(scores[t, c] for t, c in enumerate(path))
        for t in range(1, T):
            d = abs(int(views[t, path[t]]) - int(views[t - 1, path[t - 1]])) % 8
            s -= cost * min(d, 8 - d)
        return s

    best = max(itertools.product(range(k), repeat=T), key=total)
    got = choose_views(views, scores, cost)
    assert total(tuple(got)) == pytest.approx(total(best))


def _walk(direction_deg: float, n: int = 31, fps: float = 30.0, speed: float = 1.0):
    """Ground points (n, 2) of a straight walk at ``speed`` m/s, heading
    ``direction_deg`` about world +Y from +x, through (0, 0)."""
    a = np.radians(direction_deg)
    s = speed * (np.arange(n) - n // 2) / fps
    return np.stack([s * np.cos(a), -s * np.sin(a)], axis=1)


def test_ground_points_meet_the_floor_under_the_ankles():
    from stages.body.camera import orbit_camera
    from stages.body.skeleton import MARKER_INDEX
    cam = orbit_camera(np.array([0.0, 1.0, 0.0]), 30.0, 15.0, 6.0)
    mid = np.array([[0.3, -0.2], [-0.5, 0.4], [0.0, 0.0]])             # world (x, z)
    m2d = np.zeros((3, 15, 2))
    for name, dx in (("left_ankle", 0.12), ("right_ankle", -0.12)):   # either side
        pts = np.stack([mid[:, 0] + dx, np.full(3, 0.1), mid[:, 1]], axis=1)
        m2d[:, MARKER_INDEX[name]] = cam.project(pts)
    # (the image midpoint of ankles 24 cm apart is that of their 3D midpoint up to the
    # perspective, millimetres)
    np.testing.assert_allclose(ground_points(m2d, cam), mid, atol=5e-3)
    m2d[:, MARKER_INDEX["left_ankle"]] = m2d[:, MARKER_INDEX["right_ankle"]]
    exact = mid + [[-0.12, 0.0]]                                       # both on one point
    np.testing.assert_allclose(ground_points(m2d, cam), exact, atol=1e-9)
    m2d[1] = [[320.0, -4000.0]] * 15                                   # above the horizon
    assert np.isnan(ground_points(m2d, cam)[1]).all()


def test_heading_prior_prefers_the_view_that_faces_the_motion():
    # a pose facing the way it walks, seen from an orbit camera: its view (as render
    # and train-limbs count views) gets the highest prior of the eight, and more than
    # its mirror 180° - V, for walks toward, away from and across the camera
    from stages.body import quaternion as quat
    from stages.body.camera import orbit_camera
    from stages.body.skeleton import Y_DIM
    from stages.limbs2d import mirror_view, view_indices
    cam = orbit_camera(np.array([0.0, 1.0, 0.0]), 30.0, 10.0, 6.0)
    all_views = np.tile(np.arange(8), (31, 1))
    for direction in (30.0, 210.0, 75.0, 165.0, 300.0):
        Y = np.zeros((1, Y_DIM))
        Y[0, 3:7] = quat.from_rotvec(np.array([0.0, np.radians(direction), 0.0]))
        Y[0, 7::4] = 1.0
        v_true = int(view_indices(Y, cam.centre[None])[0])
        prior = heading_log_prior(all_views, _walk(direction), cam.centre, 30.0, 0.9, 0.5)
        mid = prior[15]
        assert np.argmax(mid) == v_true, (direction, v_true, mid)
        if mirror_view(v_true) != v_true:
            assert mid[v_true] > mid[mirror_view(v_true)] + 1.0
    # hand-worked: straight at the camera at 1 m/s, the view facing it (V = 0) has
    # log p = s / (sigma^2 + depth_noise^2), the opposite one minus that
    prior = heading_log_prior(np.tile(np.arange(8), (61, 1)), _walk(30.0, n=61), cam.centre,
                              30.0, 0.9, 0.5, 0.3)
    assert prior[30, 0] == pytest.approx(0.9 / 0.34, rel=0.02)
    assert prior[30, 4] == pytest.approx(-0.9 / 0.34, rel=0.02)


def test_heading_prior_ignores_a_wrong_frame_and_can_be_off():
    from stages.body.camera import orbit_camera
    cam = orbit_camera(np.array([0.0, 1.0, 0.0]), 30.0, 10.0, 6.0)
    views = np.tile(np.arange(8), (31, 1))
    g = _walk(30.0)
    clean = heading_log_prior(views, g, cam.centre, 30.0, 0.9, 0.5)
    g[15] += (3.0, -3.0)                                               # one wrong frame
    wrong = heading_log_prior(views, g, cam.centre, 30.0, 0.9, 0.5)
    assert np.all(np.argmax(wrong, axis=1) == np.argmax(clean, axis=1))
    g[20] = np.nan                                                     # unknown
    assert np.all(heading_log_prior(views, g, cam.centre, 30.0, 0.9, 0.5)[20] == 0)
    assert not heading_log_prior(views, g, cam.centre, 30.0, 0.0, 0.5).any()
    assert not heading_log_prior(views, g, cam.centre, 0.0, 0.9, 0.5).any()


def test_joint_map_is_the_brute_force_optimum():
    # a random one-view model (two Gaussians per conditional), two candidates per part:
    # the joint MAP against all 2^10 configurations
    rng = np.random.default_rng(1)
    E, C = len(DIRECTED_EDGES), 2
    cov = np.tile(np.diag([40.0, 40.0, 0.3, 0.05, 0.1]), (1, E, C, 1, 1))
    model = LimbModel(weights=np.full((1, E, C), 0.5),
                      means=rng.normal(0, 1, (1, E, C, 5)) * [10, 10, 0.5, 0.1, 0.2],
                      covariances=cov, depth_rank=np.zeros((1, 10), int),
                      can_occlude=np.zeros((1, 10, 10), bool), view_prior=np.ones(1))
    cands = [np.column_stack([rng.normal(100, 15, (2, 2)), rng.uniform(-3, 3, 2),
                              rng.uniform(150, 250, 2), rng.uniform(0.3, 1, 2)])
             for _ in range(10)]
    phi = [rng.normal(0, 3, 2) for _ in range(10)]

    def total(x):
        X = np.stack([cands[p][i] for p, i in enumerate(x)])
        return sum(phi[p][i] for p, i in enumerate(x)) + sum(
            model.conditional(0, a, b).log_density(X[a:a + 1], X[b:b + 1])[0, 0]
            for a, b in KINEMATIC_EDGES)

    best = max(itertools.product(range(2), repeat=10), key=total)
    X, score = joint_map(model, 0, cands, phi)
    assert np.allclose(X, np.stack([cands[p][i] for p, i in enumerate(best)]))
    assert score == pytest.approx(total(best), rel=1e-6)


class DepthOrder:
    """A known depth order: the left thigh (6) is in front of the right thigh (8)."""

    def occluders(self, view, part):
        return [6] if part == 8 else []


def test_a_configuration_occludes_itself_in_its_depth_order():
    # one leg-shaped blob; both thighs stacked on it (the double-counting failure)
    fg = np.zeros((120, 160), np.float32)
    fg[30:90, 70:90] = 1.0
    feats = features_from_fg(fg)
    X = np.zeros((10, 5))
    X[:] = [80.0, 60.0, np.pi / 2, 130.0, 1.0]
    loglik = _likelihood(feats, DepthOrder(), 0, None, np.random.default_rng(0), 15.0)
    alone = part_log_likelihood(feats, X[8:9], 8, effective_points=15.0)[0]
    behind = loglik(8, X[8:9], X)[0]
    # the back thigh is scored on the pixels the front one leaves: here only its side
    # bands, so it loses the evidence of the blob both claimed
    assert behind == pytest.approx(part_log_likelihood(feats, X[8:9], 8, X[[6]], [6],
                                                       effective_points=15.0)[0])
    assert alone > 0 and behind < alone - 1.0
    # the front part and a configuration-free call are not occluded
    assert loglik(6, X[6:7], X)[0] == pytest.approx(
        part_log_likelihood(feats, X[6:7], 6, effective_points=15.0)[0])
    assert loglik(8, X[8:9], None)[0] == pytest.approx(alone)


def test_nbp2d_run_through_the_cli(tmp_path):
    seq, run = tmp_path / "seq", tmp_path / "run"
    render_clip(seq, "walker/turn_left1", 4)
    r = runner.invoke(app, ["proposals", str(seq / "video.avi"), "--camera",
                            str(seq / "camera.json"), "--background",
                            str(seq / "background.png"), "--out", str(run), "--quiet",
                            "--jobs", "1"])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["train-limbs", "--config", str(ROOT / "configs" / "tiny.toml"),
                            "--mocap", str(tmp_path / "mocap.h5"), "--out",
                            str(tmp_path / "body2d.h5")])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["nbp2d", str(run), "--model", str(tmp_path / "body2d.h5"),
                            "--particles", "20", "--iterations", "2", "--views", "1",
                            "--jobs", "1", "--quiet", "--figures", "1",
                            "--truth", str(seq / "truth.h5")])
    assert r.exit_code == 0, r.output
    with h5py.File(run / "nbp2d.h5") as f, h5py.File(seq / "truth.h5") as g:
        T = len(g["markers2d"])
        assert f["map/markers2d"].shape == (T, 15, 2)
        assert f["beliefs/states"].shape == (T, 10, 20, 5)
        assert f["view_posterior"].shape == (T, 8)
        np.testing.assert_allclose(f["beliefs/weights"][()].sum(-1), 1, rtol=1e-4)
        # the whole-pose draws (nbp2d.joint_samples per frame) for predict-moe
        joint = f["beliefs/joint"][()]
        assert joint.shape == (T, 9, 10, 5) and np.isfinite(joint).all()
        assert f["done"][()].all() and f.attrs["stage"] == "nbp2d"
        edge = f["map/edge_px"][()]              # the chosen readings' occlusion edges
        assert edge.shape == (T,) and np.all((edge >= 0) & (edge <= 10))
        err = np.linalg.norm(f["map/markers2d"][()] - g["markers2d"][()], axis=-1).mean()
        # the colour model of the silhouette-only first pass (nbp2d.colour_weight): the
        # torso in the shirt's colour, the thighs in the trousers' (render's defaults),
        # and the second pass's proposals kept for the figures
        means = f["colour/means"][()]
        assert f["proposals/states"].shape == (T, 10, 100, 5)
    lab = lambda rgb: cv2.cvtColor(np.array([[rgb[::-1]]], np.float32) / 255.0,
                                   cv2.COLOR_BGR2LAB)[0, 0]
    shirt, trousers = lab((180, 45, 40)), lab((40, 55, 105))
    d = lambda a, b: float(np.linalg.norm(a - b))
    assert d(means[0], shirt) < d(means[0], trousers), means[0]
    assert d(means[6], trousers) < d(means[6], shirt), means[6]
    with h5py.File(run / "nbp2d_colour.h5") as f:
        assert 1 <= len(f["frames"]) <= 8 and f["first_pass_map"].shape[1:] == (10, 5)
    # a tiny model and few particles: not accurate, but on the person, not anywhere
    assert err < 80, err
    assert (run / "figures" / "nbp2d_00001.png").stat().st_size > 10000
    assert "2D error of map/markers2d" in r.output
    # the limb-identity pass's wiring: its image term read at each frame's chosen view
    # and pre-exchange reading (whose edge term is the stored map/edge_px), weighted by
    # identity_edge_weight, gives back map/exchanged
    from monopose_cli.nbp2d_job import identity_edge_gain
    from monopose_cli.proposals_job import read_run_inputs
    from stages import nbp2d as nbp2d_stage
    from stages.body.state2d import markers2d_from_states
    from monopose_cli import artifacts
    video, _, background, _ = read_run_inputs(run)
    model, _ = artifacts.load_limb_model(tmp_path / "body2d.h5")
    cfg = nbp2d_stage.Nbp2dConfig()
    with h5py.File(run / "nbp2d.h5") as f:
        ex, X, view = f["map/exchanged"][()], f["map/X"][()].astype(float), f["view"][()]
        person, stored_edge = f["person"][()], f["map/edge_px"][()]
    pre = apply_exchanges(X, {"arms": ex[:, 0], "legs": ex[:, 1]}, axis=1)
    gain = identity_edge_gain(video, background, model, pre, view, person, cfg, 1, False)
    assert any(np.any(g != 0) for g in gain.values()), gain
    again = limb_exchanges(markers2d_from_states(pre), person, cfg.identity_motion_px,
                           cfg.identity_cost, edge_gain=gain)
    np.testing.assert_array_equal(np.stack([again["arms"], again["legs"]], 1), ex)
    half = identity_edge_gain(video, background, model, pre, view, person,
                              dataclasses.replace(cfg, identity_edge_weight=10.0), 1, False)
    np.testing.assert_allclose(half["legs"], gain["legs"] / 2, atol=1e-9)
    from stages.features import compute_features
    from monopose_cli.proposals_job import read_frames
    img = next(iter(read_frames(video, [0])))
    dist = nbp2d_stage.edge_distance_map(compute_features(img, background), cfg.edge_band_px)
    assert nbp2d_stage.occlusion_edge_px(dist, model, int(view[0]), pre[0]) == \
        pytest.approx(float(stored_edge[0]), abs=1e-4)
    direct = nbp2d_stage.exchange_edge_gain(dist, model, int(view[0]), pre[0], 20.0)
    assert [gain[p][0] for p in ("arms", "legs")] == \
        pytest.approx([direct["arms"], direct["legs"]], abs=1e-9)
    with h5py.File(run / "nbp2d.h5") as f:
        arms, legs = f["map/exchanged"][()].sum(0)
    assert (f"limb identity: arms read the other way in {arms} frames, legs read the other "
            f"way in {legs} frames") in r.output, r.output
    # other heading-prior settings redo the view sequence (nbp2d.h5) but not the
    # per-frame work (nbp2d_views.h5 is not rewritten)
    views_file = run / "nbp2d_views.h5"
    before = views_file.stat().st_mtime_ns
    colour_before = (run / "nbp2d_colour.h5").stat().st_mtime_ns
    cfg = tmp_path / "noheading.toml"
    cfg.write_text((ROOT / "configs" / "walking.toml").read_text()
                   + "\n[nbp2d]\nheading_speed = 0.0\n")
    r = runner.invoke(app, ["nbp2d", str(run), "--model", str(tmp_path / "body2d.h5"),
                            "--config", str(cfg), "--particles", "20", "--iterations", "2",
                            "--views", "1", "--jobs", "1", "--quiet"])
    assert r.exit_code == 0, r.output
    assert views_file.stat().st_mtime_ns == before
    assert (run / "nbp2d_colour.h5").stat().st_mtime_ns == colour_before
    with h5py.File(run / "nbp2d.h5") as f:
        assert '"heading_speed": 0.0' in f.attrs["config"]
        assert f["map/markers2d"].shape == (T, 15, 2)
    # --force learns the colour again, to the same model (the first pass is
    # deterministic: a run killed before the model was written learns the same one)
    r = runner.invoke(app, ["nbp2d", str(run), "--model", str(tmp_path / "body2d.h5"),
                            "--config", str(cfg), "--particles", "20", "--iterations", "2",
                            "--views", "1", "--jobs", "2", "--quiet", "--force"])
    assert r.exit_code == 0, r.output
    assert (run / "nbp2d_colour.h5").stat().st_mtime_ns != colour_before
    with h5py.File(run / "nbp2d.h5") as f:
        np.testing.assert_array_equal(f["colour/means"][()], means)
    # labelled frames (--labels, here two frames of the truth): the colour model comes
    # from their parts, without the first pass, and the labelled frames take the
    # candidate reading that lies nearest the labels
    from monopose_cli.labels import write_labels
    from stages.body.state2d import markers2d_from_states
    with h5py.File(seq / "truth.h5") as g:
        write_labels(tmp_path / "labels.json", [0, 2], g["markers2d"][[0, 2]])
    r = runner.invoke(app, ["nbp2d", str(run), "--model", str(tmp_path / "body2d.h5"),
                            "--particles", "20", "--iterations", "2", "--views", "1",
                            "--jobs", "1", "--quiet", "--labels",
                            str(tmp_path / "labels.json")])
    assert r.exit_code == 0, r.output
    with h5py.File(run / "nbp2d_colour.h5") as f:
        assert f.attrs["source"] == "labelled frames"
        np.testing.assert_array_equal(f["frames"][()], [0, 2])
        assert f["labelled_states"].shape == (2, 10, 5)
        labelled = f["means"][()]
    assert d(labelled[0], shirt) < d(labelled[0], trousers), labelled[0]
    assert d(labelled[6], trousers) < d(labelled[6], shirt), labelled[6]
    with h5py.File(run / "nbp2d.h5") as f, h5py.File(run / "nbp2d_views.h5") as v, \
            h5py.File(seq / "truth.h5") as g:
        np.testing.assert_array_equal(f["colour/means"][()], labelled)
        # kept for the tracker (track_job.read_labels2d)
        np.testing.assert_array_equal(f["labels/frames"][()], [0, 2])
        np.testing.assert_allclose(f["labels/markers2d"][()], g["markers2d"][[0, 2]],
                                   rtol=1e-6)
        for t in (0, 2):
            # the candidates and their arms' / legs' exchanges (nbp2d.limb_identity)
            maps = v["map"][t].astype(float)                              # (k, 10, 5)
            perms = [exchange_permutation("arms"), exchange_permutation("legs")]
            variants = [maps, maps[:, perms[0]], maps[:, perms[1]], maps[:, perms[0]][:, perms[1]]]
            cand = markers2d_from_states(np.concatenate(variants))        # (4k, 15, 2)
            err = np.linalg.norm(cand - g["markers2d"][t], axis=-1).sum(-1)
            got = np.linalg.norm(f["map/markers2d"][t] - g["markers2d"][t], axis=-1).sum()
            # the labelled frame's reading is one of them, and as probable under the
            # labels as the nearest candidate read as the 2D stage read it, up to what
            # the pass leaves to the edges and continuity (LABEL_HOLD for each pair)
            assert np.min(np.abs(err - got)) < 1e-3, (t, got, err)
            lp = lambda m: -0.5 * np.sum((m - g["markers2d"][t]) ** 2) / 10.0 ** 2
            best = max(lp(c) for c in cand[:len(maps)])
            assert lp(f["map/markers2d"][t][()]) >= best - 2 * LABEL_HOLD - 1e-6, (t, got, err)
        exchanged = f["map/exchanged"][()]
        assert exchanged.shape == (T, 2) and exchanged.dtype == bool
        # every frame's reading is a candidate with its arms / legs exchanged as
        # map/exchanged says, and its beliefs and joint draws exchanged with it
        for t in range(T):
            perm = np.arange(10)
            for flag, pair in zip(exchanged[t], ("arms", "legs")):
                if flag:
                    perm = perm[exchange_permutation(pair)]
            matches = [c for c in range(v["map"].shape[1])
                       if np.array_equal(v["map"][t, c][perm], f["map/X"][t])]
            assert matches, t
            c = matches[0]
            np.testing.assert_array_equal(f["beliefs/states"][t], v["states"][t, c][perm])
            np.testing.assert_array_equal(f["beliefs/weights"][t], v["weights"][t, c][perm])
            np.testing.assert_array_equal(f["beliefs/joint"][t], v["joint"][t, c][:, perm])


def test_colour_pass_frames_are_spread_over_the_frames_with_a_person():
    from monopose_cli.nbp2d_job import colour_frames
    person = np.array([False] * 3 + [True] * 10 + [False] * 2 + [True] * 5)
    # 15 frames with a person (3..12, 15..19); positions linspace(0, 14, 4) -> 0, 5, 9, 14
    assert colour_frames(person, 4) == [3, 8, 12, 19]
    assert colour_frames(person, 100) == np.flatnonzero(person).tolist()
    assert colour_frames(np.zeros(6, bool), 8) == []


def test_second_pass_proposes_as_the_recorded_config(tmp_path):
    """The second (colour) pass proposes with proposals.h5's recorded settings; settings
    an older file lacks keep their defaults, settings it has that are gone are ignored."""
    import json

    from monopose_cli.nbp2d_job import read_proposal_config
    from stages.proposals import ProposalConfig
    path = tmp_path / "proposals.h5"
    with h5py.File(path, "w") as f:
        f.attrs["config"] = json.dumps({"proposals": {"n_keep": 50, "stride": 2,
                                                      "foreshortening": [1.0, 0.5],
                                                      "a_setting_now_gone": 3}})
    cfg = read_proposal_config(path)
    assert cfg == ProposalConfig(n_keep=50, stride=2, foreshortening=(1.0, 0.5))


def test_occlusion_edges_tell_which_limb_is_in_front():
    # two crossing thighs, the left one in front: the image's edges are every outline
    # but the right thigh's where the left one covers it. A depth order with the left
    # thigh in front explains them all (0 px); with the right one in front, the right
    # thigh's outline across the left one finds no edge there
    from types import SimpleNamespace

    from stages.body.state2d import part_corners
    from stages.nbp2d import EDGE_TRUNCATE_PX, edge_distance_map, occlusion_edge_px
    from stages.proposals import inside_trapezoids
    X = np.array([[100.0 + 60 * p, 60.0, np.pi / 2, 100.0, 0.4] for p in range(10)])
    X[6] = [300.0, 250.0, np.pi / 2 - 0.5, 150.0, 1.0]           # left thigh
    X[8] = [300.0, 250.0, np.pi / 2 + 0.5, 150.0, 1.0]           # right thigh, crossing
    H, W = 400, 800
    edges = np.zeros((H, W), bool)
    s = np.linspace(0, 1, 400)[:, None]
    for p, c in enumerate(part_corners(X)):
        for a, b in ((0, 1), (3, 2)):
            pts = c[a] + s * (c[b] - c[a])
            if p == 8:                                              # hidden by the left thigh
                pts = pts[~inside_trapezoids(pts[None], X[[6]], [6])[0]]
            ij = np.round(pts).astype(int)
            edges[ij[:, 1], ij[:, 0]] = True
    feats = SimpleNamespace(fg=np.ones((H, W), np.float32), edges=edges)
    dist = edge_distance_map(feats, 3)
    left_front = SimpleNamespace(occluders=lambda v, p: [6] if p == 8 else [])
    right_front = SimpleNamespace(occluders=lambda v, p: [8] if p == 6 else [])
    good, bad = (occlusion_edge_px(dist, m, 0, X) for m in (left_front, right_front))
    assert good < 0.02, good
    # (the mean over all 160 outline points: the few of the right thigh across the left
    # one lie up to ~10 px from an edge)
    assert bad > good + 0.08, (good, bad)
    # no edges at all: every point at the truncation
    none = edge_distance_map(SimpleNamespace(fg=feats.fg, edges=np.zeros((H, W), bool)), 3)
    assert occlusion_edge_px(none, left_front, 0, X) == EDGE_TRUNCATE_PX
    # the limb-identity pass's image term: in a view whose depth order puts the right
    # thigh in front, the reading with the legs exchanged (the old left thigh now the
    # right one, in front) explains the edges, so the edges say "exchange" by weight
    # times the difference; in the other view they say "keep"; the arms, apart and
    # unoccluded, are indifferent
    from stages.nbp2d import exchange_edge_gain
    gain = exchange_edge_gain(dist, right_front, 0, X, 20.0)
    assert gain["legs"] == pytest.approx(20.0 * (bad - good))
    assert gain["arms"] == 0.0
    assert exchange_edge_gain(dist, left_front, 0, X, 20.0)["legs"] == \
        pytest.approx(-20.0 * (bad - good))
    # the depth order is the given view's: in view 3 the right thigh is in front, in
    # view 0 neither (a model whose order depends on the view)
    by_view = SimpleNamespace(occluders=lambda v, p: [8] if (v == 3 and p == 6) else [])
    assert exchange_edge_gain(dist, by_view, 3, X, 20.0)["legs"] == \
        pytest.approx(20.0 * (bad - good))
    unordered = exchange_edge_gain(dist, by_view, 0, X, 20.0)["legs"]
    assert abs(unordered) < 0.5 * 20.0 * (bad - good), unordered


LEGS_L = [MARKER_INDEX[n] for n in ("left_hip", "left_knee", "left_ankle")]
LEGS_R = [MARKER_INDEX[n] for n in ("right_hip", "right_knee", "right_ankle")]
ARMS_L = [MARKER_INDEX[n] for n in ("left_shoulder", "left_elbow", "left_wrist")]
ARMS_R = [MARKER_INDEX[n] for n in ("right_shoulder", "right_elbow", "right_wrist")]


def walking_markers(T: int) -> np.ndarray:
    """Markers (T, 15, 2) px of a figure whose legs and arms swing in antiphase."""
    t = np.arange(T)[:, None]
    m = np.zeros((T, 15, 2))
    m[:, :, 1] = np.arange(15)[None] * 10.0          # distinct heights, fixed
    swing = 40.0 * np.sin(2 * np.pi * t / 30.0)      # px, 30-frame gait cycle
    m[:, LEGS_L, 0] = 300 + swing
    m[:, LEGS_R, 0] = 300 - swing
    m[:, ARMS_L, 0] = 300 - 0.5 * swing
    m[:, ARMS_R, 0] = 300 + 0.5 * swing
    return m


def exchange(m: np.ndarray, frames, left, right) -> np.ndarray:
    out = m.copy()
    out[np.ix_(frames, left + right)] = m[np.ix_(frames, right + left)]
    return out


def test_limb_exchanges_find_the_frames_read_the_other_way():
    m = walking_markers(60)
    # legs read the other way in frames 4-8 (wide apart there), arms in 35-37
    wrong = exchange(exchange(m, [4, 5, 6, 7, 8], LEGS_L, LEGS_R), [35, 36, 37], ARMS_L, ARMS_R)
    got = limb_exchanges(wrong, np.ones(60, bool), 10.0, 0.5)
    np.testing.assert_array_equal(np.flatnonzero(got["legs"]), [4, 5, 6, 7, 8])
    np.testing.assert_array_equal(np.flatnonzero(got["arms"]), [35, 36, 37])
    # nothing to do on the right reading
    right = limb_exchanges(m, np.ones(60, bool), 10.0, 0.5)
    assert not right["legs"].any() and not right["arms"].any()


def test_limb_exchange_costs_against_the_continuity_it_buys():
    # three frames, each leg's markers at one point 10 px apart, the middle frame read
    # the other way: exchanging it saves 2 transitions of 6 markers moving 10 px,
    # 2 * 6 * 10^2 / (2 * 10^2) = 6 log units, so a cost below 6 exchanges it
    m = np.zeros((3, 15, 2))
    m[:, LEGS_R, 0] = 10.0
    m = exchange(m, [1], LEGS_L, LEGS_R)
    person = np.ones(3, bool)
    assert limb_exchanges(m, person, 10.0, 5.9)["legs"].tolist() == [False, True, False]
    assert not limb_exchanges(m, person, 10.0, 6.1)["legs"].any()
    # a frame without a person links to nothing: its reading is kept as it is
    person[1] = False
    assert not limb_exchanges(m, person, 10.0, 0.1)["legs"].any()
    # the image's say: a still scene, the edges for exchanging the legs in frames 3-5
    # by g each; at a cost of 2 a frame that gains 3 g - 3 x 2 - two jumps of 3, so
    # g = 5 exchanges them (+3), g = 3.5 not (-1.5); all 9 frames would gain 3 g - 18
    still = np.zeros((9, 15, 2))
    still[:, LEGS_R, 0] = 10.0
    for g, expected in ((5.0, [3, 4, 5]), (3.5, [])):
        gain = {"arms": np.zeros(9), "legs": np.where(np.isin(np.arange(9), [3, 4, 5]), g, 0.0)}
        got = limb_exchanges(still, np.ones(9, bool), 10.0, 2.0, edge_gain=gain)
        np.testing.assert_array_equal(np.flatnonzero(got["legs"]), expected)


def test_labelled_frames_hold_their_left_and_right():
    m = walking_markers(20)
    wrong = exchange(m, np.arange(20), LEGS_L, LEGS_R)    # every frame the other way
    # continuity alone cannot tell (every frame alike); a labelled frame can
    assert not limb_exchanges(wrong, np.ones(20, bool), 10.0, 0.5)["legs"].any()

    label_prior = partial(label_log_prior, frames=np.array([10]), labels=m[[10]],
                          sigma_px=10.0)           # frame 10 labelled with the truth
    got = limb_exchanges(wrong, np.ones(20, bool), 10.0, 0.5, label_prior)
    assert got["legs"].all() and not got["arms"].any()
    # a long still stretch read the other way: exchanging it all costs more than the
    # two jumps around the labelled frame, which still takes its labels' reading
    still = np.repeat(m[:1], 400, axis=0)
    wrong = exchange(still, np.arange(400), LEGS_L, LEGS_R)
    label_prior = partial(label_log_prior, frames=np.array([200]), labels=still[[200]],
                          sigma_px=10.0)
    got = limb_exchanges(wrong, np.ones(400, bool), 10.0, 0.5, label_prior)
    assert got["legs"][200] and not got["arms"].any()
    # labels that leave the legs out hold nothing
    partial_labels = still[[200]].copy()
    partial_labels[:, LEGS_L + LEGS_R] = np.nan
    label_prior = partial(label_log_prior, frames=np.array([200]), labels=partial_labels,
                          sigma_px=10.0)
    assert not limb_exchanges(wrong, np.ones(400, bool), 10.0, 0.5, label_prior)["legs"].any()


def test_apply_exchanges_permutes_the_parts_of_the_named_frames():
    a = np.arange(3 * 10 * 2, dtype=float).reshape(3, 10, 2)
    out = apply_exchanges(a, {"legs": np.array([False, True, False]),
                              "arms": np.array([False, True, True])}, axis=1)
    np.testing.assert_array_equal(out[0], a[0])
    np.testing.assert_array_equal(out[1], a[1][[0, 1, 4, 5, 2, 3, 8, 9, 6, 7]])
    np.testing.assert_array_equal(out[2], a[2][[0, 1, 4, 5, 2, 3, 6, 7, 8, 9]])
    assert exchange_permutation("legs").tolist() == [0, 1, 2, 3, 4, 5, 8, 9, 6, 7]
    # joint samples (T, S, 10, 5): the part axis is 2
    j = np.random.default_rng(0).normal(size=(2, 4, 10, 5))
    out = apply_exchanges(j, {"arms": np.array([True, False])}, axis=2)
    np.testing.assert_array_equal(out[0], j[0][:, [0, 1, 4, 5, 2, 3, 6, 7, 8, 9]])
    np.testing.assert_array_equal(out[1], j[1])


def test_keep_limb_identity_exchanges_every_array_of_the_chosen_reading():
    from monopose_cli.nbp2d_job import keep_limb_identity
    from stages.body.state2d import markers2d_from_states, states_from_markers2d
    from stages.nbp2d import Nbp2dConfig
    T, n, S = 30, 6, 4
    m = walking_markers(T)
    truth_map = np.stack([states_from_markers2d(mk, 400.0) for mk in m])     # (T, 10, 5)
    np.testing.assert_allclose(markers2d_from_states(truth_map), m, atol=1e-6)
    legs = exchange_permutation("legs")
    wrong = np.array([5, 6, 7, 8])                                           # legs apart
    rng = np.random.default_rng(1)
    states = truth_map[:, :, None] + rng.normal(0, 1, (T, 10, n, 5))       # (T, 10, n, 5)
    weights = rng.dirichlet(np.ones(n), size=(T, 10))                        # (T, 10, n)
    joint = truth_map[:, None] + rng.normal(0, 1, (T, S, 10, 5))            # (T, S, 10, 5)
    chosen = {"map": truth_map.copy(), "states": states.copy(), "weights": weights.copy(),
              "joint": joint.copy()}
    for name, axis in (("map", 1), ("states", 1), ("weights", 1), ("joint", 2)):
        chosen[name][wrong] = np.take(chosen[name][wrong], legs, axis=axis)  # read wrong
    ex = keep_limb_identity(chosen, np.ones(T, bool), Nbp2dConfig(), None)
    np.testing.assert_array_equal(np.flatnonzero(ex["legs"]), wrong)
    assert not ex["arms"].any()
    np.testing.assert_allclose(chosen["map"], truth_map)
    np.testing.assert_allclose(chosen["states"], states)
    np.testing.assert_allclose(chosen["weights"], weights)
    np.testing.assert_allclose(chosen["joint"], joint)
    assert keep_limb_identity(chosen, np.ones(T, bool), Nbp2dConfig(limb_identity=False),
                              None) is None
