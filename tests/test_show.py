"""``monopose show``: a PNG of one frame of a run (belief samples and the projected 3D
pose on the frame, a zoom, the 3D pose in the world); one-line errors."""
import subprocess
import sys

import cv2
import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from conftest import render_clip

from monopose_cli import artifacts
from monopose_cli.app import app
from monopose_cli.proposals_job import read_frames, write_run_inputs
from stages.body.camera import load_camera
from stages.errors import MonoposeError

runner = CliRunner()


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    d = tmp_path_factory.mktemp("show") / "seq"
    render_clip(d, "walker/turn_left1", 4)
    return d


def make_run(seq, run, nbp2d=True, track=True, moe=False):
    """A run folder of the clip: beliefs around the true 2D states, the true 3D markers."""
    with h5py.File(seq / "truth.h5") as f:
        X, markers = f["X"][()].astype(float), f["markers"][()]
    T, N = len(X), 30
    rng = np.random.default_rng(0)
    write_run_inputs(run, seq / "video.avi", seq / "camera.json",
                     cv2.imread(str(seq / "background.png")), "file")
    if nbp2d:
        states = X[:, :, None] + rng.normal(size=(T, 10, N, 5)) * [3, 3, 0.05, 0, 0.02]
        with artifacts.atomic_h5(run / "nbp2d.h5") as f:
            artifacts.stamp(f, "nbp2d", {}, "test")
            f["beliefs/states"] = states.astype(np.float32)
            f["beliefs/weights"] = rng.random((T, 10, N)).astype(np.float32)
            f["done"] = np.ones(T, bool)
    for ok, name, stage in ((track, "track.h5", "track"), (moe, "moe.h5", "predict-moe")):
        if ok:
            with artifacts.atomic_h5(run / name) as f:
                artifacts.stamp(f, stage, {}, "test")
                f["markers3d"] = markers.astype(np.float32)
                f["done"] = np.ones(T, bool)
    return markers


def test_show_draws_the_frame(seq, tmp_path):
    run = tmp_path / "run"
    markers = make_run(seq, run)
    r = runner.invoke(app, ["show", str(run), "--frame", "2"])
    assert r.exit_code == 0, (r.output, r.exception)
    png = run / "figures" / "show_00002.png"
    assert str(png) in r.output and "2D beliefs, 3D track" in r.output
    img = cv2.imread(str(png))
    frame = read_frames(seq / "video.avi", [2])[0]
    H, W = frame.shape[:2]
    assert img.shape[0] == H and img.shape[1] > W + H      # frame, zoom, 3D view
    u, v = np.round(load_camera(seq / "camera.json").project(markers[2, 0] / 1000)).astype(int)
    box = (slice(v - 6, v + 7), slice(u - 6, u + 7))        # around the projected pelvis
    diff = np.abs(img[:H, :W][box].astype(int) - frame[box].astype(int)).sum(-1)
    assert (diff > 60).mean() > 0.3                         # the skeleton is drawn there
    right = img[:, -H:]
    assert right.std() > 10 and (right < 100).any()         # a drawn plot, not blank


def test_show_falls_back_to_moe_and_writes_out(seq, tmp_path):
    run = tmp_path / "run"
    make_run(seq, run, nbp2d=False, track=False, moe=True)
    out = tmp_path / "pics" / "f0.png"
    r = runner.invoke(app, ["show", str(run), "--frame", "0", "--out", str(out)])
    assert r.exit_code == 0, (r.output, r.exception)
    assert "3D moe" in r.output and "beliefs" not in r.output
    assert cv2.imread(str(out)).shape[0] == 480


@pytest.mark.parametrize("frame, message", [("5", "--frame: 5 is outside 0..4"),
                                            ("-1", "--frame: -1 is outside 0..4")])
def test_a_bad_frame_is_a_one_line_error(seq, tmp_path, frame, message):
    run = tmp_path / "run"
    make_run(seq, run)
    r = runner.invoke(app, ["show", str(run), "--frame", frame])
    assert isinstance(r.exception, MonoposeError), (r.output, r.exception)
    assert str(r.exception).startswith(message) and "\n" not in str(r.exception)
    assert not (run / "figures").exists()


def test_missing_artifacts_are_one_line_errors(seq, tmp_path):
    run = tmp_path / "run"
    make_run(seq, run, nbp2d=False, track=False)
    r = subprocess.run([sys.executable, "-m", "monopose_cli", "show", str(run), "--frame",
                        "1"], capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        f"error: {run}: nothing to show (no nbp2d.h5, track.h5 or moe.h5); run "
        f"`monopose infer` first"]
    r = runner.invoke(app, ["show", str(tmp_path / "nowhere"), "--frame", "0"])
    assert "not a run folder" in str(r.exception)
    (run / "track.h5").write_text("not hdf5")
    r = runner.invoke(app, ["show", str(run), "--frame", "0"])
    assert "track.h5: not an HDF5 file" in str(r.exception)
