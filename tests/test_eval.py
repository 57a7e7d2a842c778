"""``monopose eval``: metrics against hand-worked values, the JSON report, refusals of
bad truth files and options (one line naming the file), and the figures."""
import json
import subprocess
import sys
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from monopose_cli import artifacts
from monopose_cli.app import app
from monopose_cli.eval_job import crop_boxes, evaluate_run, overlay_frames
from monopose_cli.proposals_job import write_run_inputs
from stages.body.camera import look_at
from stages.body.skeleton import MARKER_NAMES, forward_kinematics, rest_pose

ROOT = Path(__file__).resolve().parent.parent
runner = CliRunner()
T = 25
CAMERA = look_at([0.5, 0.3, 4.0], [0.5, 0.0, 0.0], width=160, height=120, focal=100)


def poses(n: int = T, seed: int = 0) -> np.ndarray:
    """Real poses (n, 47): the rest pose walking along +x, turning and bending."""
    rng = np.random.default_rng(seed)
    Y = rest_pose(n)
    Y[:, 0] = np.linspace(0, 1, n)
    a = np.linspace(0, 0.6, n)
    Y[:, 3:7] = np.stack([np.cos(a / 2), 0 * a, np.sin(a / 2), 0 * a], axis=1)
    for k in range(10):
        q = np.concatenate([np.ones((n, 1)), rng.normal(0, 0.2, (n, 3))], axis=1)
        Y[:, 7 + 4 * k:11 + 4 * k] = q / np.linalg.norm(q, axis=1, keepdims=True)
    return Y


def truth_markers() -> np.ndarray:
    return forward_kinematics(poses()).markers * 1000.0


def write_truth(path: Path, markers: np.ndarray, markers2d: np.ndarray | None = None,
                names=MARKER_NAMES) -> Path:
    with h5py.File(path, "w") as f:
        d = f.create_dataset("markers", data=markers.astype(np.float32))
        d.attrs["names"] = json.dumps(list(names))
        d.attrs["units"] = "mm"
        if markers2d is not None:
            f.create_dataset("markers2d", data=markers2d.astype(np.float32))
        f.attrs["fps"] = 10.0
    return path


def write_artifact(path: Path, stage: str, datasets: dict) -> None:
    with artifacts.atomic_h5(path) as f:
        artifacts.stamp(f, stage, {"test": True}, "0")
        for name, arr in datasets.items():
            f.create_dataset(name, data=np.asarray(arr, np.float32))
        f.create_dataset("done", data=np.ones(len(next(iter(datasets.values()))), bool))


def make_run(run: Path, moe=None, track=None, nbp2d=None) -> Path:
    """A run folder with the given estimates (markers mm (T, 15, 3) or px (T, 15, 2))."""
    run.mkdir(parents=True, exist_ok=True)
    if moe is not None:
        write_artifact(run / "moe.h5", "predict-moe",
                       {"markers3d": moe, "expected": np.zeros((len(moe), 47))})
    if track is not None:
        write_artifact(run / "track.h5", "track",
                       {"markers3d": track, "pose": np.zeros((len(track), 47))})
    if nbp2d is not None:
        write_artifact(run / "nbp2d.h5", "nbp2d", {"map/markers2d": nbp2d})
    return run


def write_video(path: Path, n: int = T) -> None:
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10,
                        (CAMERA.width, CAMERA.height))
    for t in range(n):
        img = np.full((CAMERA.height, CAMERA.width, 3), 90, np.uint8)
        img[40:80, 20 + 4 * t:30 + 4 * t] = (30, 40, 200)
        w.write(img)
    w.release()


def rotation(axis, angle) -> np.ndarray:
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return cv2.Rodrigues(axis * angle)[0]


@pytest.fixture
def full_run(tmp_path):
    """A run with all three stages, inputs.json and a video; the truth with 2D."""
    gt = truth_markers()
    gt2d = CAMERA.project(gt / 1000.0)
    CAMERA.save(tmp_path / "camera.json")
    write_video(tmp_path / "video.avi")
    run = make_run(tmp_path / "run", moe=gt + [10.0, 0.0, 0.0], track=gt + [0.0, 0.0, 5.0],
                   nbp2d=gt2d + [3.0, 4.0])
    write_run_inputs(run, tmp_path / "video.avi", tmp_path / "camera.json",
                     np.full((CAMERA.height, CAMERA.width, 3), 90, np.uint8), "file")
    return run, write_truth(tmp_path / "truth.h5", gt, gt2d)


# ---------------------------------------------------------------- metrics
def test_translation_is_absolute_error_only(tmp_path):
    gt = truth_markers()
    run = make_run(tmp_path / "run", moe=gt + [10.0, 0.0, 0.0], track=gt + [0.0, -6.0, 8.0])
    r = evaluate_run(run, write_truth(tmp_path / "truth.h5", gt), figures=False)
    assert r["moe"]["mean_mm"] == pytest.approx(10, abs=1e-3)
    assert r["track"]["mean_mm"] == pytest.approx(10, abs=1e-3)
    for s in ("moe", "track"):
        assert r[s]["rel_mm"] == pytest.approx(0, abs=1e-3)
        assert r[s]["pa_mm"] == pytest.approx(0, abs=1e-3)
        assert len(r[s]["per_frame_mm"]) == T
        assert list(r[s]["per_marker_mm"]) == list(MARKER_NAMES)
    assert "nbp2d" not in r and r["info"]["stages"] == ["moe", "track"]


def test_similarity_transform_has_zero_procrustes_error(tmp_path):
    gt = truth_markers()
    c = gt.mean(axis=1, keepdims=True)
    est = 1.2 * (gt - c) @ rotation([1, 2, 3], 0.4).T + c + [50.0, 0.0, -20.0]
    run = make_run(tmp_path / "run", track=est)
    r = evaluate_run(run, write_truth(tmp_path / "truth.h5", gt), figures=False)["track"]
    assert r["pa_mm"] == pytest.approx(0, abs=1e-2)
    assert r["rel_mm"] > 20 and r["mean_mm"] > 20


def test_moving_the_pelvis_only(tmp_path):
    """Pelvis 30 mm off, the rest exact: absolute 30/15 = 2 mm; pelvis-relative: the
    14 other markers are each 30 mm off, 14 * 30 / 15 = 28 mm."""
    gt = truth_markers()
    est = gt.copy()
    est[:, 0] += [0.0, 30.0, 0.0]
    run = make_run(tmp_path / "run", moe=est)
    r = evaluate_run(run, write_truth(tmp_path / "truth.h5", gt), figures=False)["moe"]
    assert r["mean_mm"] == pytest.approx(2, abs=1e-3)
    assert r["rel_mm"] == pytest.approx(28, abs=1e-3)
    assert r["per_marker_mm"]["pelvis"] == pytest.approx(30, abs=1e-3)
    assert r["per_marker_mm"]["head"] == pytest.approx(0, abs=1e-3)


def test_2d_error_and_skip_without_truth_2d(tmp_path):
    gt = truth_markers()
    gt2d = CAMERA.project(gt / 1000.0)
    run = make_run(tmp_path / "run", moe=gt, nbp2d=gt2d + [3.0, 4.0])
    r = evaluate_run(run, write_truth(tmp_path / "t2d.h5", gt, gt2d), figures=False)
    assert r["nbp2d"]["mean_px"] == pytest.approx(5, abs=1e-3)
    assert r["nbp2d"]["per_marker_px"]["left_wrist"] == pytest.approx(5, abs=1e-3)
    assert len(r["nbp2d"]["per_frame_px"]) == T
    assert r["nbp2d"]["mirror_px"] == pytest.approx(5, abs=1e-3)   # a shift is no exchange
    r = evaluate_run(run, write_truth(tmp_path / "t3d.h5", gt), figures=False)
    assert "nbp2d" not in r and "moe" in r
    assert any("no markers2d" in n for n in r["info"]["notes"])


def test_mirror_invariant_2d_error_forgives_only_a_whole_left_right_exchange():
    from stages.body.skeleton import MARKER_NAMES
    from stages.evaluate import mirror_invariant_errors_2d
    rng = np.random.default_rng(0)
    gt = rng.uniform(0, 200, (3, 15, 2))
    names = list(MARKER_NAMES)
    swap = [names.index(n.replace("left", "@").replace("right", "left").replace("@", "right"))
            for n in names]
    est = gt.copy()
    est[0] = gt[0, swap]                        # frame 0: left and right exchanged
    est[1] = gt[1, swap] + [6.0, 8.0]           # frame 1: exchanged and shifted by 10 px
    est[2, names.index("left_wrist")] += [0.0, 15.0]   # frame 2: one marker 15 px off
    e = mirror_invariant_errors_2d(est, gt)
    np.testing.assert_allclose(e, [0.0, 10.0, 1.0], atol=1e-9)
    labelled = np.linalg.norm(est - gt, axis=-1).mean(1)
    assert labelled[0] > 10 and labelled[1] > 10          # as labelled, both are far off


def naive_project(camera, X: np.ndarray) -> np.ndarray:
    """Pinhole projection, one point at a time: u = K (R X + t), divided by depth."""
    out = np.zeros(X.shape[:-1] + (2,))
    for idx in np.ndindex(X.shape[:-1]):
        p = camera.K @ (camera.R @ X[idx] + camera.t)
        out[idx] = p[:2] / p[2]
    return out


def test_image_error_of_3d_stages_against_a_naive_projection(full_run):
    run, truth = full_run
    r = evaluate_run(run, truth, figures=False)
    gt = truth_markers()
    gt2d = naive_project(CAMERA, gt / 1000.0)
    for stage, shift in (("moe", [10.0, 0.0, 0.0]), ("track", [0.0, 0.0, 5.0])):
        est = naive_project(CAMERA, (gt + shift) / 1000.0)
        expected = np.linalg.norm(est - gt2d, axis=-1).mean()
        assert expected > 0.01           # 10 mm sideways, 5 mm in depth at 4 m, f 100 px
        assert r[stage]["image_px"] == pytest.approx(expected, rel=1e-4, abs=1e-4)
    # without the run's camera the 3D errors stand and image_px is absent, with a note
    (run / "inputs.json").unlink()
    r = evaluate_run(run, truth, figures=False)
    assert "image_px" not in r["moe"] and r["moe"]["mean_mm"] == pytest.approx(10, abs=1e-3)
    assert any("image_px" in n for n in r["info"]["notes"])


def test_crop_boxes_hold_the_person_inside_the_image():
    pts = np.array([[[50.0, 40], [60, 90]], [[0, 0], [5, 30]], [[np.nan, 1], [np.nan, 2]]])
    boxes = crop_boxes(pts, 160, 120)
    size = boxes[:, 2:] - boxes[:, :2]
    assert (size == size[0]).all() and size[0, 1] <= 120
    assert (boxes[:, :2] >= 0).all() and (boxes[:, 2] <= 160).all() and (boxes[:, 3] <= 120).all()
    assert boxes[0, 0] <= 50 and boxes[0, 1] <= 40 and boxes[0, 2] >= 60 and boxes[0, 3] >= 90


def test_overlay_frames_are_every_tenth_at_most_twelve():
    assert overlay_frames(25) == [0, 10, 20]
    many = overlay_frames(1000)
    assert len(many) == 12 and many[0] == 0 and all(t % 10 == 0 for t in many)


# ---------------------------------------------------------------- CLI
def test_cli_json_and_figures(full_run):
    run, truth = full_run
    r = runner.invoke(app, ["eval", str(run), "--truth", str(truth), "--markers", "15",
                            "--json", "--video"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert set(out) == {"nbp2d", "moe", "track", "info"}
    for s in ("moe", "track"):
        assert set(out[s]) == {"mean_mm", "rel_mm", "pa_mm", "per_marker_mm", "per_frame_mm",
                               "image_px"}
    assert set(out["nbp2d"]) == {"mean_px", "per_marker_px", "per_frame_px", "mirror_px"}
    assert out["moe"]["mean_mm"] == pytest.approx(10, abs=1e-3)
    assert out["track"]["mean_mm"] == pytest.approx(5, abs=1e-3)
    assert out["nbp2d"]["mean_px"] == pytest.approx(5, abs=1e-3)
    fig = run / "figures"
    for name in ("eval_per_frame.png", "eval_overlay.png"):
        img = cv2.imread(str(fig / name))
        assert img is not None and img.shape[0] > 100, name
    grid = cv2.imread(str(fig / "eval_overlay.png"))
    assert grid.shape[0] == 28 + 240 and grid.shape[1] >= 3 * 120   # frames 0, 10, 20
    cap = cv2.VideoCapture(str(fig / "eval_overlay.avi"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == T
    cap.release()
    assert not [p for p in fig.iterdir() if p.name.startswith(".")]


def test_cli_table_and_no_figures(tmp_path):
    gt = truth_markers()
    run = make_run(tmp_path / "run", track=gt + [0.0, 0.0, 7.0])
    r = runner.invoke(app, ["eval", str(run), "--truth",
                            str(write_truth(tmp_path / "truth.h5", gt)), "--no-figures"])
    assert r.exit_code == 0, r.output
    row = next(line for line in r.stdout.splitlines() if line.startswith("track"))
    assert row.split()[1:] == ["7.0", "0.0", "0.0", "-"]   # no camera: no 2D column
    assert not (run / "figures").exists()


def monopose(*args):
    return subprocess.run([sys.executable, "-m", "monopose_cli", *map(str, args)],
                          capture_output=True, text=True, cwd=ROOT)


@pytest.mark.parametrize("case, needle", [
    ("frames", "truth.h5: 24 frames but"),
    ("names", "truth.h5: 'markers' marker 3 is named 'right_shoulder'"),
    ("markers", "--markers: only the 15-marker set"),
    ("shape", "truth.h5: 'markers' has shape (25, 14, 3)"),
    ("missing", "nope.h5: truth file not found"),
    ("nothdf5", "truth.h5: not an HDF5 file"),
    ("norun", "empty: no nbp2d.h5, moe.h5 or track.h5"),
    ("notdone", "moe.h5: not every frame is done"),
    ("video", "--video: "),
])
def test_refusals_are_one_line(tmp_path, case, needle):
    gt = truth_markers()
    run = make_run(tmp_path / "run", moe=gt)
    truth, extra = tmp_path / "truth.h5", []
    if case == "frames":
        write_truth(truth, gt[:-1])
    elif case == "names":
        names = list(MARKER_NAMES)
        names[3], names[6] = names[6], names[3]
        write_truth(truth, gt, names=names)
    elif case == "shape":
        write_truth(truth, gt[:, :14], names=MARKER_NAMES[:14])
    elif case == "nothdf5":
        truth.write_text("not hdf5")
    else:
        write_truth(truth, gt)
    if case == "markers":
        extra = ["--markers", "14"]
    elif case == "missing":
        truth = tmp_path / "nope.h5"
    elif case == "norun":
        run = tmp_path / "empty"
        run.mkdir()
    elif case == "notdone":
        with h5py.File(run / "moe.h5", "a") as f:
            f["done"][3] = False
    elif case == "video":
        extra = ["--video"]                  # the run has no inputs.json
    r = monopose("eval", run, "--truth", truth, *extra)
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert needle in lines[0]
    assert not (run / "figures").exists()
