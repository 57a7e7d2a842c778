"""A small `infer` run through the CLI on a short rendered clip: every artifact, the
stage caching, and `eval --json`."""
import dataclasses
import json
import shutil

import h5py
import numpy as np
from typer.testing import CliRunner

from conftest import render_clip

from monopose_cli.app import app
from stages.body.skeleton import MARKER_NAMES

ROOT = __import__("pathlib").Path(__file__).resolve().parent.parent
runner = CliRunner()


def test_infer_then_eval_through_the_cli(tmp_path):
    seq, run = tmp_path / "seq", tmp_path / "run"
    render_clip(seq, "walker/turn_right1", 4)
    args = ["infer", str(seq / "video.avi"), "--camera", str(seq / "camera.json"),
            "--out", str(run), "--config", str(ROOT / "configs" / "tiny.toml"),
            "--models", str(tmp_path / "models"), "--mocap", str(tmp_path / "mocap.h5"),
            "--jobs", "1", "--quiet"]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    assert "frames/s" in r.output and "track.h5" in r.output
    with h5py.File(seq / "truth.h5") as g:
        T = len(g["markers"])
    stages = {"proposals.h5": "proposals", "nbp2d.h5": "nbp2d", "moe.h5": "predict-moe",
              "track.h5": "track"}
    for name, stage in stages.items():
        with h5py.File(run / name) as f:
            assert f.attrs["stage"] == stage
            for key in ("schema_version", "config", "config_hash", "inputs_hash"):
                assert key in f.attrs, (name, key)
            assert f["done"].shape == (T,) and f["done"][()].all()
    with h5py.File(run / "moe.h5") as f:
        assert f["expected"].shape == (T, 47)
        assert f["samples"].shape == (T, 3 * 2 * 2, 47)
        np.testing.assert_allclose(f["weights"][()].sum(1), 1, rtol=1e-5)
    with h5py.File(run / "track.h5") as f:
        pose, markers = f["pose"][()], f["markers3d"][()]
        assert pose.shape == (T, 47) and markers.shape == (T, 15, 3)
        assert json.loads(f["markers3d"].attrs["names"]) == list(MARKER_NAMES)
        assert f["samples"].shape == (T, 30, 47)
        np.testing.assert_allclose(f["weights"][()].sum(1), 1, rtol=1e-4)
        q = pose[:, 3:].reshape(T, 11, 4)
        np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1, atol=1e-6)
        # candidates: 2 runs, the MoE expected pose, and the 3 depth mirrors of them
        took = f["smoothed/run"][()]
        assert took.shape == (T,) and took.min() >= 0 and took.max() < 6
        assert np.isfinite(f["log_likelihood"][()]).all()
        image_px = f["image_px"][()]
        assert image_px.shape == (T,) and np.all(image_px[np.isfinite(image_px)] >= 0)
        # the person's width measured in the video (our renderer's body: the model's)
        width = f.attrs["measured_radius_scale"]
        assert 0.9 < width < 1.15, width
        assert f.attrs["radius_scale"] in (1.0, width)
    assert "image fit: median" in r.output
    assert f"body width measured {width:.2f} x the model's" in r.output
    # the tracker on two workers (its smoother runs shared out one task per worker, its
    # frames in chunks) gives exactly the one-job track
    two = tmp_path / "run2"
    shutil.copytree(run, two)
    r = runner.invoke(app, ["track", str(two), "--model",
                            str(tmp_path / "models" / "walking_noisy2d.h5"), "--config",
                            str(ROOT / "configs" / "tiny.toml"), "--jobs", "2", "--force",
                            "--quiet"])
    assert r.exit_code == 0, r.output
    with h5py.File(run / "track.h5") as a, h5py.File(two / "track.h5") as b:
        names = []
        a.visititems(lambda n, o: names.append(n) if isinstance(o, h5py.Dataset) else None)
        assert "pose" in names and "samples" in names
        for n in names:
            assert np.array_equal(a[n][()], b[n][()], equal_nan=True), n
    # every stage is cached: a second run recomputes nothing and gives the same poses
    before = {n: (run / n).stat().st_mtime_ns for n in stages}
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    assert "image fit: median" in r.output
    assert {n: (run / n).stat().st_mtime_ns for n in stages} == before
    # a changed upstream artifact (here: other proposal scores) re-runs what depends on
    # it, even though its config is the same
    with h5py.File(run / "proposals.h5", "a") as f:
        f["scores"][0] = f["scores"][0] - 1.0
    edited = (run / "proposals.h5").stat().st_mtime_ns
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    after = {n: (run / n).stat().st_mtime_ns for n in stages}
    assert after["proposals.h5"] == edited          # still valid for its config and video
    assert all(after[n] != before[n] for n in ("nbp2d.h5", "moe.h5", "track.h5"))
    r = runner.invoke(app, ["eval", str(run), "--truth", str(seq / "truth.h5"), "--json",
                            "--no-figures"])
    assert r.exit_code == 0, r.output
    res = json.loads(r.stdout)
    assert set(res) >= {"nbp2d", "moe", "track"}
    assert "mean_px" in res["nbp2d"]
    for k in ("moe", "track"):
        assert set(res[k]) >= {"mean_mm", "rel_mm", "pa_mm", "per_marker_mm", "per_frame_mm"}
        assert len(res[k]["per_frame_mm"]) == T
        # a tiny model on 5 frames: not accurate (accuracy is `make bench`'s), but a
        # person-shaped pose near the right place, not garbage
        assert res[k]["rel_mm"] < 500 and res[k]["mean_mm"] < 2000, res[k]
    # and the body width the tracker measured and used, as in track.h5
    with h5py.File(run / "track.h5") as f:
        assert res["track"]["radius_scale"] == f.attrs["radius_scale"]
        assert res["track"]["measured_radius_scale"] == f.attrs["measured_radius_scale"]
    r = runner.invoke(app, ["eval", str(run), "--truth", str(seq / "truth.h5"), "--no-figures"])
    assert f"body width: measured {res['track']['measured_radius_scale']:.2f} x the " \
           f"model's, tracked with {res['track']['radius_scale']:.2f}" in r.output
    # predict.ground_weight reaches the MoE's depth solve: the model's own weight (< 0)
    # gives the run's poses; another weight moves the roots, not the pose shapes
    from monopose_cli.moe_job import MoeRunConfig, run_predict_moe
    model = tmp_path / "models" / "walking_noisy2d.h5"
    base = MoeRunConfig(poses_2d=3, per_pose=2)
    with h5py.File(run / "moe.h5") as f:
        ours = f["expected"][()]
    roots = {}
    for w in (-1.0, 0.0, 100.0):
        other = tmp_path / f"run_w{w}"
        shutil.copytree(run, other)
        run_predict_moe(other, model, dataclasses.replace(base, ground_weight=w), jobs=1,
                        force=True, progress=False)
        with h5py.File(other / "moe.h5") as f:
            Y = f["expected"][()]
        np.testing.assert_allclose(Y[:, 3:], ours[:, 3:], atol=1e-9)   # same shapes
        roots[w] = Y[:, :3]
    np.testing.assert_allclose(roots[-1.0], ours[:, :3], atol=1e-9)
    assert np.abs(roots[100.0] - roots[0.0]).max() > 0.01                 # metres
