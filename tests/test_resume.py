"""Resume, cache and recompute of the per-frame stages through the real command line.

- ``proposals`` killed with SIGKILL part-way through leaves no ``proposals.h5`` (only
  its partial file), and the rerun resumes from the done frames and gives exactly what
  an uninterrupted run gives;
- ``predict-moe RUN/`` resumes a partial file the same way, reuses a finished artifact,
  recomputes (and says so) when the config changes, and recomputes on ``--force``.

The subprocesses run with one BLAS thread: on this small, shared machine BLAS threads
cost several times the run time and change nothing that is tested here.
"""
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from monopose_cli import artifacts
from monopose_cli.proposals_job import write_run_inputs
from monopose_cli.runner import partial_path

ROOT = Path(__file__).resolve().parent.parent
TINY = ROOT / "configs" / "tiny.toml"
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
       "MKL_NUM_THREADS": "1"}


def cmd(*args):
    return [sys.executable, "-m", "monopose_cli", *map(str, args)]


def monopose(*args):
    return subprocess.run(cmd(*args), capture_output=True, text=True, env=ENV)


def done_mask(path):
    """The ``done`` mask of an HDF5 file another process may be writing (None if it
    cannot be read right now)."""
    try:
        with h5py.File(path, "r", locking=False) as f:
            return f["done"][()]
    except (OSError, KeyError, ValueError):
        return None


def read(path, *names):
    with h5py.File(path, "r") as f:
        return [f[n][()] for n in names]


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    """walker/turn_left1 at 10 fps: 13 frames, two chunks of 8 with --jobs 1."""
    d = tmp_path_factory.mktemp("resume")
    r = monopose("render", "--clip", "walker/turn_left1", "--fps", "10", "--out", d / "seq")
    assert r.returncode == 0, r.stderr
    return d / "seq"


def proposals_cmd(seq, run):
    return cmd("proposals", seq / "video.avi", "--camera", seq / "camera.json",
               "--background", seq / "background.png", "--out", run, "--jobs", "1", "--quiet")


def test_proposals_killed_part_way_resume_to_the_same_result(seq, tmp_path):
    full, run = tmp_path / "full", tmp_path / "run"
    r = subprocess.run(proposals_cmd(seq, full), capture_output=True, text=True, env=ENV)
    assert r.returncode == 0, r.stderr
    part = partial_path(run / "proposals.h5")

    # Run, and kill it once some but not all frames are done. The process is stopped
    # (SIGSTOP) while its partial file is read and runs only ~20 ms between looks, so
    # it cannot finish unseen however fast the machine; it is killed while stopped, so
    # the state read is the state it leaves.
    proc = subprocess.Popen(proposals_cmd(seq, run), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, env=ENV)
    seen, deadline = None, time.monotonic() + 300
    try:
        while proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
            proc.send_signal(signal.SIGSTOP)
            d = done_mask(part) if part.exists() else None
            if d is not None and d.any() and not d.all():
                seen = d
                proc.send_signal(signal.SIGKILL)
                break
            proc.send_signal(signal.SIGCONT)
    finally:
        if proc.poll() is None:
            proc.kill()          # SIGKILL ends a stopped process too
        _, err = proc.communicate(timeout=60)
    assert seen is not None, f"proposals ended (rc {proc.returncode}) before it could be " \
                             f"killed part-way: {err.decode()[-500:]}"
    assert proc.returncode == -signal.SIGKILL

    # a half-written artifact is never taken for a finished one
    assert not (run / "proposals.h5").exists()
    np.testing.assert_array_equal(done_mask(part), seen)
    r = monopose("nbp2d", run, "--model", tmp_path / "no_model.h5")
    assert r.returncode != 0 and "proposals.h5: file not found" in r.stderr, r.stderr

    # the rerun resumes from the done frames and gives what an uninterrupted run gives
    r = subprocess.run(proposals_cmd(seq, run), capture_output=True, text=True, env=ENV)
    assert r.returncode == 0, r.stderr
    assert f"resuming, {seen.sum()} of {len(seen)} frames already done" in r.stderr
    assert not part.exists()
    states, scores, done = read(run / "proposals.h5", "states", "scores", "done")
    want_states, want_scores = read(full / "proposals.h5", "states", "scores")
    assert done.all() and len(done) == len(seen)
    assert np.array_equal(states, want_states) and np.array_equal(scores, want_scores)


# --------------------------------------------------------------------- predict-moe
@pytest.fixture(scope="module")
def moe_setup(seq, tmp_path_factory):
    """A tiny MoE model, and a run folder whose nbp2d.h5 holds beliefs around the true
    2D part states (the 2D stage itself is tested elsewhere; here only the runner's
    bookkeeping around predict-moe matters)."""
    d = tmp_path_factory.mktemp("moe")
    r = monopose("data", "--out", d / "mocap.h5")
    assert r.returncode == 0, r.stderr
    r = monopose("train-moe", "--config", TINY, "--mocap", d / "mocap.h5", "--views", "2",
                 "--out", d / "tiny.h5")
    assert r.returncode == 0, r.stderr
    X = read(seq / "truth.h5", "X")[0].astype(np.float64)                    # (T, 10, 5)
    T, N = len(X), 20
    rng = np.random.default_rng(0)
    noise = rng.normal(size=(T, 10, N, 5)) * [3.0, 3.0, 0.05, 2.0, 0.02]
    template = d / "run"
    import cv2
    write_run_inputs(template, seq / "video.avi", seq / "camera.json",
                     cv2.imread(str(seq / "background.png")), "file")
    with h5py.File(template / "nbp2d.h5", "w") as f:
        artifacts.stamp(f, "nbp2d", {"test": "beliefs around the truth"}, "0" * 16)
        f["map/X"] = X.astype(np.float32)
        f["beliefs/states"] = (X[:, :, None] + noise).astype(np.float32)
        f["beliefs/weights"] = np.full((T, 10, N), 1.0 / N, np.float32)
        f["done"] = np.ones(T, bool)
    return d / "tiny.h5", template


def _moe_run(template, path):
    shutil.copytree(template, path)
    return path


def test_predict_moe_resumes_reuses_and_recomputes(moe_setup, tmp_path):
    model, template = moe_setup
    args = ["--model", model, "--jobs", "1", "--quiet", "--poses-2d", "3", "--per-pose", "2"]
    full = _moe_run(template, tmp_path / "full")
    r = monopose("predict-moe", full, *args)
    assert r.returncode == 0, r.stderr
    names = ("expected", "markers3d", "samples", "weights")
    want = read(full / "moe.h5", *names)
    T = len(want[0])

    # a rerun with the same inputs and config reuses the artifact
    mtime = (full / "moe.h5").stat().st_mtime_ns
    r = monopose("predict-moe", full, *args)
    assert r.returncode == 0 and (full / "moe.h5").stat().st_mtime_ns == mtime, r.stderr
    assert "recomputing" not in r.stderr and "resuming" not in r.stderr

    # interrupted: the partial file a killed run leaves (frames 0..4 done, the rest not
    # written; predict-moe does 16 frames per task, so a 13-frame run cannot be killed
    # part-way and the partial is made by hand)
    run = _moe_run(template, tmp_path / "run")
    part = partial_path(run / "moe.h5")
    shutil.copy(full / "moe.h5", part)
    with h5py.File(part, "r+") as f:
        f["done"][5:] = False
        for n in names:
            f[n][5:] = 0
    r = monopose("predict-moe", run, *args)
    assert r.returncode == 0, r.stderr
    assert f"resuming, 5 of {T} frames already done" in r.stderr
    assert not part.exists()
    got = read(run / "moe.h5", *names)
    for n, a, b in zip(names, got, want):
        assert np.array_equal(a, b), n

    # another config: the finished artifact is recomputed, and it says so
    r = monopose("predict-moe", run, *args[:-1], "3")
    assert r.returncode == 0, r.stderr
    assert "moe.h5: made with another config or inputs; recomputing" in r.stderr
    samples, = read(run / "moe.h5", "samples")
    assert samples.shape == (T, 3 * 2 * 3, 47)
    with h5py.File(run / "moe.h5") as f:
        assert json.loads(f.attrs["config"])["predict_moe"]["per_pose"] == 3

    # a partial of another config (--per-pose 3) is not resumed
    os.replace(run / "moe.h5", part)
    with h5py.File(part, "r+") as f:
        f["done"][5:] = False
    r = monopose("predict-moe", run, *args)
    assert r.returncode == 0, r.stderr
    assert "starting over" in r.stderr and "resuming" not in r.stderr
    for n, a in zip(names, read(run / "moe.h5", *names)):
        assert np.array_equal(a, want[names.index(n)]), n

    # --force recomputes a finished artifact (to the same numbers)
    mtime = (run / "moe.h5").stat().st_mtime_ns
    r = monopose("predict-moe", run, *args, "--force")
    assert r.returncode == 0, r.stderr
    assert (run / "moe.h5").stat().st_mtime_ns != mtime
    for n, a, b in zip(names, read(run / "moe.h5", *names), want):
        assert np.array_equal(a, b), n
