"""Bad input through the real command line (a subprocess each): a non-zero exit, one line
on stderr naming the file or option (no traceback), and nothing valid-looking written.

The fixtures are built once per module from one tiny rendered clip (--fps 4): modified
copies of its camera, video, background and truth, and small hand-made artifacts (stamped
like the real ones) so that each stage reaches the input it is being tested on without
training or computing anything.
"""
import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest

from monopose_cli import artifacts
from monopose_cli.proposals_job import write_run_inputs
from stages.body.skeleton import MARKER_NAMES, N_PARTS

ROOT = Path(__file__).resolve().parent.parent


def monopose(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "monopose_cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd)


def _stamped(path, stage, datasets=None, attrs=None, version=None):
    """A small HDF5 file stamped as an artifact of ``stage``."""
    with h5py.File(path, "w") as f:
        artifacts.stamp(f, stage, {"test": stage}, "0" * 16)
        for k, v in (attrs or {}).items():
            f.attrs[k] = v
        for k, v in (datasets or {}).items():
            f.create_dataset(k, data=v)
        if version is not None:
            f.attrs["schema_version"] = version


def _camera(seq, out, change):
    cam = json.loads((seq / "camera.json").read_text())
    change(cam)
    out.write_text(json.dumps(cam))   # NaN is written as JSON's NaN (Python reads it)
    return out


def _truth(seq, out, change):
    shutil.copy(seq / "truth.h5", out)
    with h5py.File(out, "r+") as f:
        change(f)
    return out


@pytest.fixture(scope="module")
def fx(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad_input")
    seq = d / "seq"
    r = monopose("render", "--clip", "walker/turn_left1", "--fps", "4", "--out", seq)
    assert r.returncode == 0, r.stderr
    with h5py.File(seq / "truth.h5") as f:
        T = len(f["markers"])
        markers = f["markers"][()]

    # videos
    (d / "empty.avi").write_bytes(b"")
    (d / "truncated.avi").write_bytes((seq / "video.avi").read_bytes()[:2048])
    (d / "text").mkdir()
    (d / "text" / "video.avi").write_text("this is not a video\n" * 50)
    # cameras
    _camera(seq, d / "cam_small.json", lambda c: c.update(width=320, height=240))
    _camera(seq, d / "cam_nokey.json", lambda c: c.pop("K"))
    _camera(seq, d / "cam_k23.json", lambda c: c.update(K=c["K"][:2]))
    _camera(seq, d / "cam_notrot.json",
            lambda c: c.update(R=(2 * np.asarray(c["R"])).tolist()))
    _camera(seq, d / "cam_nan.json", lambda c: c.update(t=[c["t"][0], float("nan"),
                                                           c["t"][2]]))
    _camera(seq, d / "cam_focal.json",
            lambda c: c.update(K=[[-600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]]))
    (d / "cam_json.json").write_text("{not json")
    # background of the wrong size
    bg = cv2.imread(str(seq / "background.png"))
    cv2.imwrite(str(d / "bg_small.png"), cv2.resize(bg, (320, 240)))
    # truth files
    def fewer(f):
        m = f["markers"][()]
        names = f["markers"].attrs["names"]
        del f["markers"]
        f["markers"] = m[:-1]
        f["markers"].attrs["names"] = names
        if "markers2d" in f:
            m2 = f["markers2d"][()]
            del f["markers2d"]
            f["markers2d"] = m2[:-1]
    _truth(seq, d / "truth_short.h5", fewer)
    names = list(MARKER_NAMES)
    names[1] = "neck"
    _truth(seq, d / "truth_names.h5",
           lambda f: f["markers"].attrs.__setitem__("names", json.dumps(names)))
    # models: of the wrong kind, of another schema version, not HDF5 at all
    _stamped(d / "limbs.h5", "train-limbs", attrs={"kind": "limb-model"})
    _stamped(d / "moe_model.h5", "train-moe", attrs={"kind": "pose-predictor"})
    _stamped(d / "moe_no_heading.h5", "train-moe", {"temporal_rates": np.ones(47)},
             attrs={"kind": "pose-predictor"})
    _stamped(d / "moe_no_library.h5", "train-moe",
             {"temporal_rates": np.ones(47), "heading": np.array([0.9, 0.2, 0.5])},
             attrs={"kind": "pose-predictor"})
    _stamped(d / "limbs_v99.h5", "train-limbs", attrs={"kind": "limb-model"}, version=99)
    (d / "notes.h5").write_text("a text file, not a model\n")
    # run folders, each with just the inputs its stage reads
    for name in ("run_nbp", "run_moe", "run_track", "run_eval"):
        write_run_inputs(d / name, seq / "video.avi", seq / "camera.json", bg, "file")
    _stamped(d / "run_nbp" / "proposals.h5", "proposals",
             {"states": np.zeros((T, N_PARTS, 100, 5), np.float32),
              "scores": np.zeros((T, N_PARTS, 100), np.float32), "done": np.ones(T, bool)})
    _stamped(d / "run_moe" / "nbp2d.h5", "nbp2d",
             {"map/X": np.zeros((T, N_PARTS, 5), np.float32),
              "beliefs/states": np.zeros((T, N_PARTS, 20, 5), np.float32),
              "beliefs/weights": np.full((T, N_PARTS, 20), 0.05, np.float32),
              "done": np.ones(T, bool)})
    _stamped(d / "run_track" / "moe.h5", "predict-moe",
             {"expected": np.zeros((T, 47)), "samples": np.zeros((T, 4, 47), np.float32),
              "done": np.ones(T, bool)})
    _stamped(d / "run_eval" / "track.h5", "track",
             {"markers3d": markers.astype(np.float32), "pose": np.zeros((T, 47)),
              "done": np.ones(T, bool)})
    with h5py.File(d / "run_eval" / "track.h5", "r+") as f:
        f["markers3d"].attrs["names"] = json.dumps(list(MARKER_NAMES))
    # labelled frames
    (d / "labels_json.json").write_text('{"frames": [')
    good = [[100.0 + i, 200.0] for i in range(len(MARKER_NAMES))]
    (d / "labels_frame.json").write_text(json.dumps(
        {"frames": [{"frame": 999, "markers2d": good}]}))
    (d / "labels_count.json").write_text(json.dumps(
        {"frames": [{"frame": 0, "markers2d": good[:-1]}]}))
    (d / "labels_value.json").write_text(json.dumps(
        {"frames": [{"frame": 0, "markers2d": good[:-1] + [[1.0, "x"]]}]}))
    # configs
    (d / "unknown_key.toml").write_text("[track]\nn_particle = 100\n")
    (d / "out_of_range.toml").write_text("[track]\nn_particles = 1\n")
    (d / "zero_width.toml").write_text("[chamfer]\nradius_scale = 0.0\n")
    (d / "negative_margin.toml").write_text("[chamfer]\nperson_margin = -0.1\n")
    return d


P = "proposals {seq}/video.avi --camera {seq}/camera.json --out {o}/run"
NBP2D_OUT = ["{d}/run_nbp/nbp2d.h5", "{d}/run_nbp/nbp2d_views.h5",
             "{d}/run_nbp/.nbp2d_views.partial.h5"]
# id, command line, what stderr must name, files that must not exist afterwards
CASES = [
    ("missing video", "proposals {d}/nope.avi --camera {seq}/camera.json --out {o}/run",
     ["nope.avi", "not found"], ["{o}/run"]),
    ("empty video", "proposals {d}/empty.avi --camera {seq}/camera.json --out {o}/run",
     ["empty.avi"], ["{o}/run"]),
    ("truncated video",
     "proposals {d}/truncated.avi --camera {seq}/camera.json --out {o}/run",
     ["truncated.avi"], ["{o}/run"]),
    ("text as video",
     "proposals {d}/text/video.avi --camera {seq}/camera.json --out {o}/run",
     ["text/video.avi"], ["{o}/run"]),
    ("video size != camera",
     "proposals {seq}/video.avi --camera {d}/cam_small.json --out {o}/run",
     ["video.avi", "640x480", "320x240"], ["{o}/run"]),
    ("camera missing key", "proposals {seq}/video.avi --camera {d}/cam_nokey.json "
     "--out {o}/run", ["cam_nokey.json", "'K'"], ["{o}/run"]),
    ("camera K shape", "proposals {seq}/video.avi --camera {d}/cam_k23.json --out {o}/run",
     ["cam_k23.json", "'K'", "shape"], ["{o}/run"]),
    ("camera R not a rotation",
     "proposals {seq}/video.avi --camera {d}/cam_notrot.json --out {o}/run",
     ["cam_notrot.json", "'R'", "rotation"], ["{o}/run"]),
    ("camera NaN t", "proposals {seq}/video.avi --camera {d}/cam_nan.json --out {o}/run",
     ["cam_nan.json", "'t'", "non-finite"], ["{o}/run"]),
    ("camera focal <= 0",
     "proposals {seq}/video.avi --camera {d}/cam_focal.json --out {o}/run",
     ["cam_focal.json", "focal"], ["{o}/run"]),
    ("camera not JSON", "proposals {seq}/video.avi --camera {d}/cam_json.json --out {o}/run",
     ["cam_json.json", "JSON"], ["{o}/run"]),
    ("background size", P + " --background {d}/bg_small.png",
     ["bg_small.png", "320x240", "640x480"], ["{o}/run"]),
    ("truth frame count", "eval {d}/run_eval --truth {d}/truth_short.h5",
     ["truth_short.h5", "frames"], ["{d}/run_eval/figures"]),
    ("truth marker names", "eval {d}/run_eval --truth {d}/truth_names.h5",
     ["truth_names.h5", "neck", "thorax"], ["{d}/run_eval/figures"]),
    ("limb model to predict-moe (file)",
     "predict-moe {seq}/truth.h5 --model {d}/limbs.h5 --camera {seq}/camera.json "
     "--out {o}/moe_out.h5", ["limbs.h5", "train-moe"], ["{o}/moe_out.h5"]),
    ("limb model to predict-moe (run)", "predict-moe {d}/run_moe --model {d}/limbs.h5",
     ["limbs.h5", "train-moe"], ["{d}/run_moe/moe.h5", "{d}/run_moe/.moe.partial.h5"]),
    ("limb model to track", "track {d}/run_track --model {d}/limbs.h5",
     ["limbs.h5", "train-moe"], ["{d}/run_track/track.h5"]),
    ("MoE model to nbp2d", "nbp2d {d}/run_nbp --model {d}/moe_model.h5",
     ["moe_model.h5", "train-limbs"],
     NBP2D_OUT),
    ("model not HDF5 (nbp2d)", "nbp2d {d}/run_nbp --model {d}/notes.h5",
     ["notes.h5", "not an HDF5 file"], NBP2D_OUT),
    ("model not HDF5 (predict-moe)",
     "predict-moe {seq}/truth.h5 --model {d}/notes.h5 --camera {seq}/camera.json "
     "--out {o}/moe_out.h5", ["notes.h5", "not an HDF5 file"], ["{o}/moe_out.h5"]),
    ("model schema version", "nbp2d {d}/run_nbp --model {d}/limbs_v99.h5",
     ["limbs_v99.h5", "schema version 99"], NBP2D_OUT),
    ("unknown action (train-moe)", "train-moe --action swimming --mocap {o}/mocap.h5 "
     "--out {o}/swim.h5", ["--action", "swimming"], ["{o}/swim.h5", "{o}/mocap.h5"]),
    ("unknown action (infer)", "infer {seq}/video.avi --camera {seq}/camera.json "
     "--model swimming --out {o}/run --models {o}/models --mocap {o}/mocap.h5",
     ["--model", "swimming"], ["{o}/run", "{o}/models", "{o}/mocap.h5"]),
    ("config unknown key", "track {d}/run_track --model {d}/moe_model.h5 "
     "--config {d}/unknown_key.toml", ["unknown_key.toml", "track.n_particle"],
     ["{d}/run_track/track.h5"]),
    ("model without a heading model", "track {d}/run_track --model {d}/moe_no_heading.h5",
     ["moe_no_heading.h5", "heading", "train-moe"], ["{d}/run_track/track.h5"]),
    ("model without a limb library", "track {d}/run_track --model {d}/moe_no_library.h5",
     ["moe_no_library.h5", "limb library", "train-moe"], ["{d}/run_track/track.h5"]),
    ("config out of range", "track {d}/run_track --model {d}/moe_model.h5 "
     "--config {d}/out_of_range.toml", ["out_of_range.toml", "track.n_particles"],
     ["{d}/run_track/track.h5"]),
    ("config width out of range", "track {d}/run_track --model {d}/moe_model.h5 "
     "--config {d}/zero_width.toml", ["zero_width.toml", "chamfer.radius_scale"],
     ["{d}/run_track/track.h5"]),
    ("config margin out of range", "track {d}/run_track --model {d}/moe_model.h5 "
     "--config {d}/negative_margin.toml", ["negative_margin.toml", "chamfer.person_margin"],
     ["{d}/run_track/track.h5"]),
    ("config out of range (infer)", "infer {seq}/video.avi --camera {seq}/camera.json "
     "--config {d}/out_of_range.toml --out {o}/run --models {o}/models --mocap "
     "{o}/mocap.h5", ["out_of_range.toml", "track.n_particles"], ["{o}/run", "{o}/models"]),
    ("option out of range", "nbp2d {d}/run_nbp --model {d}/limbs.h5 --particles 1",
     ["--particles"], NBP2D_OUT),
    ("figure frame outside the video", "nbp2d {d}/run_nbp --model {d}/limbs.h5 "
     "--figures 0,999", ["--figures", "999"], NBP2D_OUT),
    ("option missing", "proposals {seq}/video.avi --out {o}/run", ["--camera"], ["{o}/run"]),
    ("labels not JSON", "nbp2d {d}/run_nbp --model {d}/limbs.h5 --labels "
     "{d}/labels_json.json", ["labels_json.json", "not JSON"], NBP2D_OUT),
    ("labelled frame outside the video", "nbp2d {d}/run_nbp --model {d}/limbs.h5 --labels "
     "{d}/labels_frame.json", ["labels_frame.json", "999"], NBP2D_OUT),
    ("labels with 14 markers", "nbp2d {d}/run_nbp --model {d}/limbs.h5 --labels "
     "{d}/labels_count.json", ["labels_count.json", "15 markers"], NBP2D_OUT),
    ("labelled marker not a number", "nbp2d {d}/run_nbp --model {d}/limbs.h5 --labels "
     "{d}/labels_value.json", ["labels_value.json", "right_ankle"], NBP2D_OUT),
    ("labels checked before infer runs", "infer {seq}/video.avi --camera {seq}/camera.json "
     "--labels {d}/labels_frame.json --out {o}/run --models {o}/models --mocap "
     "{o}/mocap.h5", ["labels_frame.json", "999"], ["{o}/run", "{o}/models", "{o}/mocap.h5"]),
]


@pytest.fixture(scope="module")
def results(fx):
    """Every case's subprocess, two at a time (each is mostly Python start-up); the
    outputs a case names go into its own empty folder {o}."""
    from concurrent.futures import ThreadPoolExecutor

    def run(i):
        o = fx / "cases" / str(i)
        o.mkdir(parents=True)
        return monopose(*CASES[i][1].format(d=fx, seq=fx / "seq", o=o).split(), cwd=o)
    with ThreadPoolExecutor(2) as pool:
        return list(pool.map(run, range(len(CASES))))


@pytest.mark.parametrize("i", range(len(CASES)), ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_and_writes_nothing(fx, results, i):
    _, args, names, absent = CASES[i]
    r, o = results[i], fx / "cases" / str(i)
    assert r.returncode != 0, r.stdout
    err = r.stderr.strip()
    assert "Traceback" not in err, err
    lines = err.splitlines()
    if lines and lines[0].startswith("Usage:"):      # click's own usage error
        assert r.returncode == 2 and any(l.startswith("Error:") for l in lines), err
        msg = err
    else:
        assert len(lines) == 1, err
        assert lines[0].startswith("error: "), err
        msg = lines[0]
    for n in names:
        assert n in msg, (n, msg)
    for a in absent:
        path = Path(a.format(d=fx, o=o))
        assert not path.exists(), (str(path), msg)
    assert not any(o.iterdir()), list(o.iterdir())      # nothing at all in the case's folder


# --------------------------------------------------------------- frames without a person
def test_frames_without_a_person_do_not_crash(fx, tmp_path):
    """A video whose frames 1 and 2 show only the empty scene goes through proposals and
    nbp2d: every frame done, finite results. (A frame with no foreground used to be
    searched at the fine position stride over the whole image: 12 s and
    0.7 GB for one frame.)"""
    from threadpoolctl import threadpool_limits

    from stages import limbs2d
    from stages.features import compute_features
    from stages.lift3d import ViewSampling
    from stages.mocap import clip_path, read_clip
    from stages.proposals import ProposalConfig, make_grid

    seq = fx / "seq"
    bg = cv2.imread(str(seq / "background.png"))
    cap = cv2.VideoCapture(str(seq / "video.avi"))
    frames = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        frames.append(img)
    cap.release()
    empty = [1, 2]
    video = tmp_path / "video.avi"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 4,
                        (bg.shape[1], bg.shape[0]))
    for i, img in enumerate(frames):
        w.write(bg if i in empty else img)
    w.release()

    # an empty frame is searched coarsely, not at the foreground's stride
    cfg = ProposalConfig()
    grid = make_grid(compute_features(bg, bg), cfg)
    H, W = bg.shape[:2]
    assert max(len(c) for _, _, c in grid.maps) < W * H / cfg.stride ** 2 / 16

    run = tmp_path / "run"
    r = monopose("proposals", video, "--camera", seq / "camera.json", "--background",
                 seq / "background.png", "--out", run, "--jobs", "1", "--quiet")
    assert r.returncode == 0, r.stderr
    assert "no person found in 2 of" in r.stderr and "frames: 1, 2" in r.stderr
    with h5py.File(run / "proposals.h5") as f:
        states, scores, done = f["states"][()], f["scores"][()], f["done"][()]
    assert done.all() and len(done) == len(frames)
    assert np.isfinite(states).all() and np.isfinite(scores).all()
    person = [i for i in range(len(frames)) if i not in empty]
    # the empty frames' best proposals score far below the person's
    assert scores[empty, :, 0].mean() < 0.2 * scores[person, :, 0].mean()

    # a small 2D limb model (two train clips, four views each, one Gaussian)
    Y = np.concatenate([read_clip(clip_path(c), name=c).Y
                        for c in ("walker/turn_left0", "humanoid3d_walk")])
    with threadpool_limits(1):
        model = limbs2d.fit_limb_model(Y, limbs2d.LimbTraining(
            views=ViewSampling(views_per_pose=4), components=1))
    artifacts.save_limb_model(tmp_path / "limbs.h5", model, {"action": "walking"}, "0" * 16)
    r = monopose("nbp2d", run, "--model", tmp_path / "limbs.h5", "--particles", "20",
                 "--iterations", "1", "--views", "1", "--jobs", "1", "--quiet")
    assert r.returncode == 0, r.stderr
    with h5py.File(run / "nbp2d.h5") as f:
        m2d, done, found = f["map/markers2d"][()], f["done"][()], f["person"][()]
    assert done.all() and m2d.shape == (len(frames), 15, 2) and np.isfinite(m2d).all()
    # the frames without a person are reported, per frame, and marked
    np.testing.assert_array_equal(np.flatnonzero(~found), empty)
    assert "no person found in 2 of" in r.stderr and "frames: 1, 2" in r.stderr
