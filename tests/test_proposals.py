"""Features, part likelihoods, proposals, the per-frame runner and the proposals CLI."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest

from monopose_cli.runner import config_hash, frame_rng, partial_path, run_per_frame
from stages.body.camera import look_at
from stages.body.skeleton import PART_LENGTHS, PART_RADII
from stages.body.state2d import endpoints_from_states
from stages.features import (EPS, compute_features, estimate_background, features_from_fg,
                             foreground_probability)
from stages.proposals import (KAPPA, ProposalConfig, _band, part_log_likelihood, propose,
                              proposals_from_features, scale_range)

ROOT = Path(__file__).resolve().parents[1]


def trapezoid(X, part, widen=0.0):
    """Corners of a part's trapezoid, its radii widened by ``widen`` px per side."""
    a = np.array([np.cos(X[2]), np.sin(X[2])])
    n = np.array([-a[1], a[0]])
    h = 0.5 * X[3] * X[4] * PART_LENGTHS[part]
    r0, r1 = X[3] * PART_RADII[part] + widen
    c = X[:2]
    return np.array([c - h * a - r0 * n, c + h * a - r1 * n, c + h * a + r1 * n,
                     c - h * a + r0 * n])


def mask_of(poly, shape, scale=8):
    """A polygon's pixel mask, rasterised at ``scale`` x sub-pixel precision."""
    m = np.zeros(shape, np.uint8)
    cv2.fillConvexPoly(m, np.round(poly * scale).astype(np.int32), 1, cv2.LINE_8,
                       shift=int(np.log2(scale)))
    return m.astype(bool)


def naive_log_likelihood(fg, X, part, up=4):
    """The pixel sums of the likelihood with filled masks: sum of l over the trapezoid
    minus the sum over the side bands, / KAPPA, on a ``up`` x finer pixel grid (so the
    masks' areas are the polygons' areas). Returns (value, sum of |l| / KAPPA)."""
    p = np.clip(fg, EPS, 1 - EPS)
    l = np.log(p) - np.log1p(-p)
    H, W = fg.shape
    # pixel (I, J) of the fine grid sits at ((J + 0.5) / up - 0.5, (I + 0.5) / up - 0.5)
    lf = cv2.resize(l, (W * up, H * up), interpolation=cv2.INTER_LINEAR)
    to_fine = lambda poly: (poly + 0.5) * up - 0.5
    inside = mask_of(to_fine(trapezoid(X, part)), lf.shape)
    # the side bands: the trapezoid widened by each end's band width, minus the inside
    outer = mask_of(to_fine(trapezoid(X, part, widen=_band(X[3] * PART_RADII[part]))),
                    lf.shape)
    band = outer & ~inside
    a = up * up * KAPPA
    return ((lf[inside].sum() - lf[band].sum()) / a,
            (np.abs(lf[inside]).sum() + np.abs(lf[band]).sum()) / a)


def smooth_fg(shape=(120, 160), seed=0):
    rng = np.random.default_rng(seed)
    fg = rng.uniform(0, 1, (shape[0] // 20, shape[1] // 20)).astype(np.float32)
    return cv2.resize(fg, shape[::-1], interpolation=cv2.INTER_CUBIC).clip(0, 1)


# ---------------------------------------------------------------- likelihood
def test_vectorised_likelihood_matches_naive_pixel_sums():
    fg = smooth_fg()
    feats = features_from_fg(fg)
    rng = np.random.default_rng(1)
    for part in (0, 3, 6):
        X = np.column_stack([rng.uniform(50, 110, 4), rng.uniform(40, 80, 4),
                             rng.uniform(-np.pi, np.pi, 4), rng.uniform(100, 140, 4),
                             rng.uniform(0.6, 1.0, 4)])
        fast = part_log_likelihood(feats, X, part)
        naive, mass = np.array([naive_log_likelihood(fg, x, part) for x in X]).T
        # sampled sums against pixel sums: within 6% of the evidence mass |l|
        assert np.all(np.abs(fast - naive) < 0.06 * mass + 0.5), (fast, naive, mass)


def test_likelihood_exact_on_a_filled_part():
    """A part exactly covered by foreground, with background around, scores the
    analytic value: (A_in - (-A_out)) * logit(1 - EPS) / KAPPA (up to the pseudo-points)."""
    X = np.array([80.0, 60.0, 0.3, 120.0, 1.0])
    fg = mask_of(trapezoid(X, 6), (120, 160)).astype(np.float32)
    s_in = part_log_likelihood(features_from_fg(fg), X[None], 6)[0]
    assert s_in > 0
    assert part_log_likelihood(features_from_fg(1 - fg), X[None], 6)[0] < -s_in * 0.5


def test_occluded_points_are_ignored():
    rng = np.random.default_rng(2)
    fg = np.zeros((120, 160), np.float32)
    back = np.array([80.0, 60.0, 0.0, 120.0, 1.0])     # a thigh, horizontal
    front = np.array([80.0, 60.0, np.pi / 2, 120.0, 1.0])  # a forearm across it
    fg[mask_of(trapezoid(back, 6), fg.shape)] = 1
    fg[mask_of(trapezoid(front, 3), fg.shape)] = 1
    other = fg.copy()
    occ = mask_of(trapezoid(front, 3, widen=2), fg.shape)
    other[occ] = rng.uniform(0, 1, occ.sum())          # change the occluder's pixels
    f1, f2 = features_from_fg(fg), features_from_fg(other)
    a = part_log_likelihood(f1, back[None], 6, front[None], [3])
    b = part_log_likelihood(f2, back[None], 6, front[None], [3])
    np.testing.assert_allclose(a, b, rtol=1e-6)
    # per-state occluders (n, m, 5) give the same
    c = part_log_likelihood(f2, back[None], 6, front[None, None], [3])
    np.testing.assert_allclose(b, c)
    # without the occluder the changed pixels do matter
    assert abs(part_log_likelihood(f1, back[None], 6)[0] -
               part_log_likelihood(f2, back[None], 6)[0]) > 1e-3
    # a part fully inside a (wider) occluder has no evidence: log phi = 0
    assert part_log_likelihood(f2, back[None], 6, back[None], [0])[0] == 0


@pytest.mark.parametrize("shared", [True, False])
def test_inside_trapezoids_matches_a_naive_polygon_test(shared):
    """inside_trapezoids (one product for all occluder frames) against OpenCV's
    point-in-polygon test on each occluder's corners, point by point, OR-ed over them;
    with one set of occluders for all point sets and with one set per point set, and
    with the same points for every set ((1, P, 2))."""
    from stages.body.state2d import part_corners_of
    from stages.proposals import inside_trapezoids
    rng = np.random.default_rng(5)
    n, P, m = 7, 400, 3
    parts = [6, 2, 0]
    base = np.column_stack([rng.uniform(60, 140, m), rng.uniform(60, 140, m),
                            rng.uniform(-np.pi, np.pi, m), rng.uniform(100, 300, m),
                            rng.uniform(0.1, 1.2, m)])
    occ = base if shared else base[None] + rng.normal(0, 1, (n, m, 5)) * [8, 8, 0.5, 0, 0]
    pts = rng.uniform(0, 200, (n, P, 2))
    got = inside_trapezoids(pts, occ, parts)
    assert got.shape == (n, P) and 0.05 < got.mean() < 0.9      # both answers occur
    same = inside_trapezoids(pts[:1], occ, parts)               # (1, P, 2) points
    for i in range(n):
        o = occ if shared else occ[i]
        for points, result in ((pts[i], got[i]), (pts[0], same[i if not shared else 0])):
            want, near = np.zeros(P, bool), np.full(P, np.inf)
            for k in range(m):           # signed distance to the polygon, > 0 inside
                poly = part_corners_of(o[k], parts[k]).astype(np.float32).reshape(-1, 1, 2)
                d = np.array([cv2.pointPolygonTest(poly, tuple(map(float, q)), True)
                              for q in points])
                want |= d >= 0
                near = np.minimum(near, np.abs(d))
            far = near > 1e-3                   # not on a side (float32 corners)
            assert far.mean() > 0.99
            np.testing.assert_array_equal(result[far], want[far])


def test_inside_trapezoids_empty_shapes():
    """No points, no point sets, no occluders: empty or all-False answers of the
    documented shapes."""
    from stages.proposals import inside_trapezoids
    occ = np.array([[50.0, 50.0, 0.3, 200.0, 1.0]])
    assert inside_trapezoids(np.zeros((3, 0, 2)), occ, [6]).shape == (3, 0)
    assert inside_trapezoids(np.zeros((0, 4, 2)), occ, [6]).shape == (0, 4)
    none = inside_trapezoids(np.full((2, 4, 2), 50.0), np.zeros((0, 5)), [])
    assert none.shape == (2, 4) and not none.any()
    none = inside_trapezoids(np.full((2, 4, 2), 50.0), np.zeros((2, 0, 5)), [])
    assert none.shape == (2, 4) and not none.any()
    assert inside_trapezoids(np.full((2, 4, 2), 50.0), occ, [6]).all()   # the centre


# ---------------------------------------------------------------- rendered frame
@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    from stages import render
    from stages.render import RenderConfig, SequenceRenderer  # noqa: F401
    pytest.importorskip("pybullet")
    out = tmp_path_factory.mktemp("seq") / "tl1"
    r = subprocess.run([sys.executable, "-m", "monopose_cli", "render", "--clip",
                        "walker/turn_left1", "--out", str(out), "--fps", "6"],
                       cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return out


def _frame(seq, i=0):
    cap = cv2.VideoCapture(str(seq / "video.avi"))
    cap.set(cv2.CAP_PROP_POS_FRAMES, i)
    ok, img = cap.read()
    assert ok
    return img


def test_true_states_beat_perturbed(rendered):
    from stages.body.camera import load_camera  # noqa: F401
    frame, bg = _frame(rendered), cv2.imread(str(rendered / "background.png"))
    with h5py.File(rendered / "truth.h5") as f:
        X = f["X"][0]
    feats = compute_features(frame, bg)
    # perturbations: shifts, a rotation, a 30% narrower part (same length), a 30% smaller
    # part. (Larger-than-true parts are not tested: a part that grows along a chain of
    # foreground, e.g. a thigh reaching into torso and shin, or over the other leg,
    # covers more foreground and can score higher; silhouettes do not tell where a limb
    # ends, the 2D body model does.)
    wins = 0
    for p in (0, 1, 6, 7, 8, 9):       # parts that are mostly visible from this view
        x = X[p]
        base = part_log_likelihood(feats, x[None], p)[0]
        pert = np.array([x + [12, 0, 0, 0, 0], x + [0, -12, 0, 0, 0],
                         x + [0, 0, 0.6, 0, 0], x * [1, 1, 1, 0.7, 1 / 0.7], x * [1, 1, 1, 0.7, 1]])
        wins += np.sum(base > part_log_likelihood(feats, pert, p))
    assert wins >= 0.9 * 6 * 5


def test_proposals_find_most_parts(rendered):
    from stages.body.camera import load_camera
    cam = load_camera(rendered / "camera.json")
    frame, bg = _frame(rendered), cv2.imread(str(rendered / "background.png"))
    with h5py.File(rendered / "truth.h5") as f:
        X = f["X"][0]
    feats = compute_features(frame, bg)
    cfg = ProposalConfig()
    states, scores = proposals_from_features(feats, cam, cfg)
    assert states.shape == (10, 100, 5) and scores.shape == (10, 100)
    assert np.all(np.diff(scores, axis=1) <= 1e-9)
    s_min, s_max = scale_range(feats.fg, cam)
    assert s_min < np.median(X[:, 3]) < s_max
    ends = endpoints_from_states(states.transpose(1, 0, 2))             # (100, 10, 2, 2)
    err = np.linalg.norm(ends - endpoints_from_states(X)[None], axis=-1).mean(-1).min(0)
    assert np.sum(err < 15) >= 7, err
    # propose on its own gives the same as through proposals_from_features
    st0, sc0 = propose(feats, 0, 100, scale_range=(s_min, s_max), config=cfg)
    np.testing.assert_allclose(sc0, scores[0])


def test_foreground_ignores_shadow_and_gain():
    rng = np.random.default_rng(3)
    bg = rng.integers(60, 200, (60, 80, 3)).astype(np.uint8)
    bg = cv2.GaussianBlur(bg, (0, 0), 3)
    frame = (bg.astype(float) * 1.15).clip(0, 255)                    # brighter lighting
    frame[10:50, 5:25] *= 0.6                                           # a shadow
    frame[20:40, 50:65] = (30, 160, 40)                                 # a person
    frame = (frame + rng.normal(0, 2, frame.shape)).clip(0, 255).astype(np.uint8)
    p = foreground_probability(frame, bg)
    assert p.dtype == np.float32 and p.shape == (60, 80)
    assert p[23:37, 53:62].mean() > 0.8
    assert p[12:48, 7:23].mean() < 0.2
    assert p[45:, 30:].mean() < 0.1


def _floor_scene(rng: np.random.Generator, shape=(80, 120)) -> np.ndarray:
    """A bluish-grey textured floor (BGR, float)."""
    bg = np.empty(shape + (3,))
    bg[:] = (104, 110, 121)
    bg += cv2.GaussianBlur(rng.normal(0, 6, shape + (3,)), (0, 0), 2)
    return bg.clip(0, 255)


def _with_noise(rng: np.random.Generator, image: np.ndarray) -> np.ndarray:
    return (image + rng.normal(0, 2, image.shape)).clip(0, 255).astype(np.uint8)


def test_foreground_finds_clothes_like_the_background():
    # neutral grey trousers on a bluish-grey floor: darker by 0.77 (as a shadow would
    # be) and hardly another chromaticity, yet far above the sensor noise
    rng = np.random.default_rng(5)
    bg = _floor_scene(rng)
    frame = bg.copy()
    frame[20:60, 40:52] = 85.0
    frame[20:60, 70:82] = (40, 160, 200)                               # a contrasting part
    frame, bg = _with_noise(rng, frame), _with_noise(rng, bg)
    p = foreground_probability(frame, bg)
    assert p[22:58, 42:50].mean() > 0.8
    assert p[22:58, 72:80].mean() > 0.9
    assert p[:, :30].mean() < 0.1 and p[:, 95:].mean() < 0.1
    # a fixed threshold at that sensitivity would do too, but widen strong outlines:
    # see the next test; at the earlier, lower sensitivity the trousers were lost
    assert foreground_probability(frame, bg, chroma_scale=4.0)[22:58, 42:50].mean() < 0.5


def test_foreground_sensitivity_holds_for_a_close_person():
    # a person nearer the camera (the shirt alone a fifth of the image) does not widen
    # the noise scale that the camouflaged trousers are measured against
    rng = np.random.default_rng(7)
    bg = _floor_scene(rng)
    frame = bg.copy()
    frame[5:35, 25:95] = (40, 60, 200)                                 # 22% of the image
    frame[35:78, 40:52] = 85.0
    frame, bg = _with_noise(rng, frame), _with_noise(rng, bg)
    p = foreground_probability(frame, bg)
    assert p[8:32, 28:92].mean() > 0.95
    assert p[38:76, 42:50].mean() > 0.8
    assert p[45:, :30].mean() < 0.1 and p[45:, 95:].mean() < 0.1


def test_foreground_outline_of_a_strong_edge_is_not_widened():
    # a strongly contrasting part of 12 px, blurred by the optics: the local-contrast
    # threshold keeps its silhouette within 2 px of the part on either side, where a
    # fixed threshold at the same sensitivity takes in more of the blurred rim
    rng = np.random.default_rng(6)
    bg = _floor_scene(rng)
    frame = bg.copy()
    frame[20:60, 50:62] = (40, 160, 230)
    frame = cv2.GaussianBlur(frame, (0, 0), 1.2)
    frame, bg = _with_noise(rng, frame), _with_noise(rng, bg)
    width = (foreground_probability(frame, bg)[25:55] > 0.5).sum(axis=1)
    fixed = (foreground_probability(frame, bg, outline_fraction=0)[25:55] > 0.5).sum(axis=1)
    assert np.all((width >= 12) & (width <= 16)), width
    assert fixed.mean() > width.mean() + 1, (fixed, width)


def test_foreground_drops_weak_regions_without_strong_support():
    # hysteresis: small blotches a little off the background's colour (what noise,
    # JPEG blocks and a textured scene make) are not foreground unless connected to
    # strong evidence; camouflaged trousers below a contrasting shirt are, and so are
    # a small region of strong contrast and a larger camouflaged one on their own
    rng = np.random.default_rng(8)
    bg = _floor_scene(rng)
    frame = bg.copy()
    frame[10:30, 60:72] = (40, 160, 200)                               # the shirt
    frame[30:70, 60:72] = 85.0                                         # grey trousers
    for k, v in enumerate((1.1, 1.12, 1.13, 1.15)):                    # weak blotches
        frame[10 + 18 * k:15 + 18 * k, 15:20] *= (v, 1.0, 1.0)
    frame[50:56, 95:101] = (40, 160, 200)                              # a strong blob
    frame[5:25, 95:103] = 85.0                                         # camouflaged
    frame, bg = _with_noise(rng, frame), _with_noise(rng, bg)
    blotches = [(slice(11 + 18 * k, 14 + 18 * k), slice(16, 19)) for k in range(4)]
    p = foreground_probability(frame, bg)
    assert max(p[b].mean() for b in blotches) < 0.5
    assert p[32:68, 62:70].mean() > 0.8
    assert p[51:55, 96:100].mean() > 0.9
    assert p[7:23, 97:101].mean() > 0.7
    # without the hysteresis every blotch is foreground
    p0 = foreground_probability(frame, bg, support_px=0)
    assert min(p0[b].mean() for b in blotches) > 0.5
    np.testing.assert_allclose(p0[32:68, 62:70], p[32:68, 62:70])


def test_estimate_background_removes_a_moving_object():
    bg = np.full((40, 60, 3), 120, np.uint8)
    frames = np.repeat(bg[None], 9, axis=0).copy()
    for t in range(9):
        frames[t, 10:20, 5 * t:5 * t + 8] = (20, 200, 30)
    est = estimate_background(frames)
    assert np.abs(est.astype(int) - bg).max() <= 2


# ---------------------------------------------------------------- runner
class Compute:
    """A compute function with randomness from the per-frame streams."""

    def __init__(self, fail_after=None, flag=None):
        self.fail_after, self.flag = fail_after, flag

    def __call__(self, frames):
        if self.fail_after is not None and min(frames) >= self.fail_after:
            raise RuntimeError("killed")
        a = np.stack([frame_rng(7, i).normal(size=3) for i in frames])
        return {"a": a.astype(np.float32), "b": np.asarray(frames, np.int32)[:, None]}


DS = {"a": ((3,), np.float32), "b": ((1,), np.int32)}


def test_runner_resume_config_and_jobs(tmp_path):
    ref = run_per_frame(tmp_path / "ref.h5", "toy", {"k": 1}, "in", 21, Compute(), DS,
                        jobs=1, chunk=4, progress=False)
    with h5py.File(ref) as f:
        A = f["a"][()]
        assert f["done"][()].all() and f.attrs["config_hash"] == config_hash({"k": 1})
        assert list(f["b"][:, 0]) == list(range(21))
    out = tmp_path / "run" / "x.h5"
    with pytest.raises(RuntimeError):
        run_per_frame(out, "toy", {"k": 1}, "in", 21, Compute(fail_after=8), DS, jobs=1,
                      chunk=4, progress=False)
    assert not out.exists() and partial_path(out).exists()
    with h5py.File(partial_path(out)) as f:
        assert f["done"][()].sum() == 8
    run_per_frame(out, "toy", {"k": 1}, "in", 21, Compute(), DS, jobs=1, chunk=4,
                  progress=False)
    assert out.exists() and not partial_path(out).exists()
    with h5py.File(out) as f:
        np.testing.assert_array_equal(f["a"][()], A)
    # up to date: nothing recomputed (a failing compute is never called)
    run_per_frame(out, "toy", {"k": 1}, "in", 21, Compute(fail_after=0), DS, progress=False)
    # a changed config recomputes
    with pytest.raises(RuntimeError):
        run_per_frame(out, "toy", {"k": 2}, "in", 21, Compute(fail_after=0), DS,
                      progress=False, jobs=1)
    run_per_frame(out, "toy", {"k": 2}, "in", 21, Compute(), DS, jobs=2, chunk=3,
                  progress=False)
    with h5py.File(out) as f:
        assert f.attrs["config_hash"] == config_hash({"k": 2})
        np.testing.assert_array_equal(f["a"][()], A)      # 2 jobs == 1 job


def test_runner_force_and_changed_inputs(tmp_path, capsys):
    out = tmp_path / "x.h5"
    run_per_frame(out, "toy", {"k": 1}, "in", 5, Compute(), DS, progress=False, jobs=1)
    with pytest.raises(RuntimeError):
        run_per_frame(out, "toy", {"k": 1}, "in", 5, Compute(fail_after=0), DS,
                      progress=False, jobs=1, force=True)
    with pytest.raises(RuntimeError):
        run_per_frame(out, "toy", {"k": 1}, "other", 5, Compute(fail_after=0), DS,
                      progress=False, jobs=1)
    assert "recomputing" in capsys.readouterr().err


# ---------------------------------------------------------------- CLI
def _cli(*args):
    return subprocess.run([sys.executable, "-m", "monopose_cli", "proposals", *args],
                          cwd=ROOT, capture_output=True, text=True)


@pytest.fixture
def small_seq(tmp_path):
    cam = look_at([4.0, 1.2, 0.0], [0.0, 0.9, 0.0], width=64, height=48, focal=60)
    cam.save(tmp_path / "camera.json")
    w = cv2.VideoWriter(str(tmp_path / "video.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 10,
                        (64, 48))
    for t in range(3):
        img = np.full((48, 64, 3), 100, np.uint8)
        img[10:40, 20 + t:30 + t] = (20, 30, 200)
        w.write(img)
    w.release()
    cv2.imwrite(str(tmp_path / "background.png"), np.full((48, 64, 3), 100, np.uint8))
    cv2.imwrite(str(tmp_path / "small.png"), np.full((10, 10, 3), 100, np.uint8))
    (tmp_path / "notvideo.avi").write_text("hello")
    w = cv2.VideoWriter(str(tmp_path / "big.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 10,
                        (32, 24))
    w.write(np.zeros((24, 32, 3), np.uint8))
    w.release()
    return tmp_path


@pytest.mark.parametrize("case, needle", [
    ("missing", "video file not found"), ("notvideo", "not a video"),
    ("size", "camera is 64x48"), ("background", "background is 10x10"),
    ("nobackground", "background image not found")])
def test_cli_errors(small_seq, case, needle):
    d = small_seq
    video, bg = d / "video.avi", d / "background.png"
    if case == "missing":
        video = d / "nope.avi"
    elif case == "notvideo":
        video = d / "notvideo.avi"
    elif case == "size":
        video = d / "big.avi"
    elif case == "background":
        bg = d / "small.png"
    elif case == "nobackground":
        bg = d / "nope.png"
    r = _cli(str(video), "--camera", str(d / "camera.json"), "--background", str(bg),
             "--out", str(d / "run"), "--quiet")
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert needle in lines[0]
    assert not (d / "run" / "proposals.h5").exists()


def test_cli_writes_artifact(small_seq):
    d = small_seq
    r = _cli(str(d / "video.avi"), "--camera", str(d / "camera.json"), "--out",
             str(d / "run"), "--quiet", "--jobs", "1")
    assert r.returncode == 0, r.stderr
    with h5py.File(d / "run" / "proposals.h5") as f:
        assert f["states"].shape == (3, 10, 100, 5) and f["states"].dtype == np.float32
        assert f["scores"].shape == (3, 10, 100) and f["done"][()].all()
        assert f.attrs["stage"] == "proposals" and "config_hash" in f.attrs


def test_probe_without_a_sample_counts_and_checks_as_with_one(small_seq):
    from monopose_cli.proposals_job import probe_video
    from stages.body.camera import load_camera
    from stages.errors import InputError
    cam = load_camera(small_seq / "camera.json")
    info, sample = probe_video(small_seq / "video.avi", cam)
    info0, sample0 = probe_video(small_seq / "video.avi", cam, max_sample=0)
    assert info0 == info and info.n_frames == 3 and len(sample) == 3
    assert sample0.shape == (0, 48, 64, 3)
    with pytest.raises(InputError, match="camera is 64x48"):
        probe_video(small_seq / "big.avi", cam, max_sample=0)


def test_plane_sum_is_numpys_sum_over_the_colour_axis():
    # foreground_probability's per-pixel sums of three colour planes: the values of
    # x.sum(axis=2) exactly (float32 images of wide range, NaN-free)
    from stages.features import _plane_sum
    rng = np.random.default_rng(0)
    for scale in (1.0, 255.0, 1e-3):
        x = (rng.random((37, 53, 3)) * scale).astype(np.float32) + 1.0
        np.testing.assert_array_equal(_plane_sum(cv2.split(x)), x.sum(axis=2))
    x = rng.normal(size=(5, 7, 3))
    np.testing.assert_array_equal(_plane_sum([x[..., c] for c in range(3)]), x.sum(axis=2))


def test_kept_foreground_masks_are_the_trackers_foreground(small_seq):
    # proposals.h5 keeps each frame's p(fg) > 0.5 bit-packed (64 px a row: 8 bytes);
    # the tracker's Chamfer features from them equal those from the foreground computed
    # again, and a mask of another threshold is not taken
    from monopose_cli import track_job
    from monopose_cli.proposals_job import (foreground_masks, pack_mask, read_frames,
                                            read_run_inputs, unpack_mask)
    from stages.chamfer import ChamferConfig
    d = small_seq
    r = _cli(str(d / "video.avi"), "--camera", str(d / "camera.json"), "--background",
             str(d / "background.png"), "--out", str(d / "run"), "--quiet", "--jobs", "1")
    assert r.returncode == 0, r.stderr
    video, camera, bg, _ = read_run_inputs(d / "run")
    frames = read_frames(video, [0, 1, 2])
    with h5py.File(d / "run" / "proposals.h5") as f:
        assert f["foreground_mask"].shape == (3, 48, 8)
        assert f["foreground_mask"].compression == "gzip"
        kept = unpack_mask(f["foreground_mask"][()], 64)
    want = np.stack([foreground_probability(img, bg) > 0.5 for img in frames])
    assert want.any() and np.array_equal(kept, want)
    odd = np.random.default_rng(0).random((5, 13)) > 0.5       # a width not of 8 px
    assert np.array_equal(unpack_mask(pack_mask(odd), 13), odd)
    config = ChamferConfig()
    masks = foreground_masks(d / "run", config.fg_threshold)
    assert masks is not None
    assert foreground_masks(d / "run", ChamferConfig(fg_threshold=0.6).fg_threshold) is None
    a = track_job.FeatureTask(video, bg, config, 0)([0, 1, 2])
    b = track_job.FeatureTask(video, bg, config, 0, masks=masks)([0, 1, 2])
    for fa, fb in zip(a, b):
        for name in ("fg_dist", "edge_dist", "fg_points", "origin"):
            np.testing.assert_array_equal(getattr(fa, name), getattr(fb, name))


def test_cell_nms_keeps_each_cells_best_state_as_a_naive_scan_does():
    # the best state of each (u, v, phi) cell, best first, against a scan of the states
    # in descending score order (ties in index order) that keeps the first of each cell;
    # with a limit, the prefix search must give the scan's first cells, also when scores
    # tie and when the prefix holds too few cells (dense states, scores clustered about
    # a point: the fallback to all states)
    from stages.proposals import PREFIX_FACTOR, _cell_nms
    rng = np.random.default_rng(4)
    n = 3000
    cell_px, cell_rad, period = 12.0, np.pi / 8, np.pi

    def random_states(extent):
        return np.column_stack([rng.uniform(0, extent, n), rng.uniform(0, extent, n),
                                rng.uniform(-np.pi, np.pi, n), np.ones(n), np.ones(n)])

    def naive(states, scores, preselect=None):
        idx = np.arange(n)
        if preselect is not None:
            idx = np.argpartition(-scores, preselect)[:preselect]
        seen, out = set(), []
        for pos in sorted(range(len(idx)), key=lambda p: (-scores[idx[p]], p)):
            i = idx[pos]
            u, v = np.floor(states[i, :2] / cell_px).astype(int)
            a = int(np.round(np.mod(states[i, 2], period) / cell_rad)) % 8
            if (u, v, a) not in seen:
                seen.add((u, v, a))
                out.append(i)
        return np.array(out)

    sparse, dense = random_states(120.0), random_states(36.0)
    near = -np.hypot(dense[:, 0] - 18, dense[:, 1] - 18)
    for states, scores in ((sparse, rng.normal(size=n)),
                           (sparse, np.round(rng.normal(size=n), 1)),      # ties
                           (dense, near)):
        full = naive(states, scores)
        assert 50 < len(full) < n                        # cells hold several states
        np.testing.assert_array_equal(_cell_nms(states, scores, cell_px, cell_rad, period),
                                      full)
        for limit in (5, 40, len(full) // PREFIX_FACTOR + 30, len(full) - 1, len(full) + 10):
            np.testing.assert_array_equal(
                _cell_nms(states, scores, cell_px, cell_rad, period, limit=limit),
                full[:limit])
        pre = naive(states, scores, preselect=2000)
        np.testing.assert_array_equal(
            _cell_nms(states, scores, cell_px, cell_rad, period, preselect=2000, limit=30),
            pre[:30])
