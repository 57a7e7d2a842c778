"""The command line: through Typer's CliRunner for results, through a real
subprocess for errors (one line, non-zero exit, no traceback, nothing written)."""
import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from monopose_cli.app import app

ROOT = Path(__file__).resolve().parent.parent
TINY = str(ROOT / "configs" / "tiny.toml")
runner = CliRunner()


def monopose(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "monopose_cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    r = runner.invoke(app, ["data", "--out", str(d / "mocap.h5")])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["train-moe", "--config", TINY, "--mocap", str(d / "mocap.h5"),
                            "--out", str(d / "tiny.h5")])
    assert r.exit_code == 0, r.output
    return d


def test_data_lists_the_split(trained):
    with h5py.File(trained / "mocap.h5") as f:
        assert f.attrs["stage"] == "data" and f.attrs["schema_version"] == 1
        names = {f["clips"][k].attrs["name"]: f["clips"][k].attrs["split"] for k in f["clips"]}
    assert names["walker/turn_left1"] == "test" and names["humanoid3d_walk"] == "train"
    assert names["humanoid3d_dance_b"] == "test"


def test_data_with_extra_clip(tmp_path, clip_file):
    r = runner.invoke(app, ["data", "--out", str(tmp_path / "m.h5"), "--clip", str(clip_file),
                            "--action", "walking"])
    assert r.exit_code == 0, r.output
    assert "my_walk" in r.output and "walking  train" in r.output


def test_eval_moe_json(trained):
    r = runner.invoke(app, ["eval-moe", "--model", str(trained / "tiny.h5"), "--mocap",
                            str(trained / "mocap.h5"), "--json"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout.strip().splitlines()[-1])
    for k in ("moe", "ridge", "nearest"):
        assert set(out[k]) >= {"mean_mm", "rel_mm", "pa_mm", "per_marker_mm"}
        assert len(out[k]["per_marker_mm"]) == 15
        assert 0 < out[k]["rel_mm"] <= out[k]["mean_mm"] + 1e-9
    assert (trained / "tiny_eval.png").stat().st_size > 1000


def test_predict_moe_from_states(trained, tmp_path):
    from stages.body.camera import orbit_camera
    from stages.body.state2d import states_from_pose
    from stages.mocap import clip_path, read_clip
    Y = read_clip(clip_path("walker/turn_left0"), name="walker/turn_left0").Y
    cam = orbit_camera(Y[:, :3].mean(0), 30, 10, 5)
    cam.save(tmp_path / "camera.json")
    with h5py.File(tmp_path / "x.h5", "w") as f:
        f["X"] = states_from_pose(Y, cam)
    r = runner.invoke(app, ["predict-moe", str(tmp_path / "x.h5"), "--model",
                            str(trained / "tiny.h5"), "--camera", str(tmp_path / "camera.json"),
                            "--out", str(tmp_path / "moe.h5"), "--samples", "7"])
    assert r.exit_code == 0, r.output
    with h5py.File(tmp_path / "moe.h5") as f:
        assert f["samples"].shape == (len(Y), 7, 47)
        m = f["markers3d"][()]
        assert f["markers3d"].attrs["units"] == "mm"
    from stages.body.skeleton import forward_kinematics
    err = np.linalg.norm(m - forward_kinematics(Y).markers * 1000, axis=-1).mean()
    assert err < 150, err    # a train clip, a 3-expert model: roughly right in the world


def test_help_of_every_command():
    for cmd in ("data", "train-moe", "eval-moe", "sweep-moe", "predict-moe"):
        r = runner.invoke(app, [cmd, "--help"])
        assert r.exit_code == 0 and "Usage" in r.output


@pytest.mark.parametrize("args, message", [
    (["train-moe", "--action", "jumping"], "--action: unknown action 'jumping'"),
    (["eval-moe", "--model", "no/such.h5"], "no/such.h5: file not found"),
    (["train-moe", "--config", "{cfg}"], "unknown key 'moe.experts'"),
    (["train-moe", "--config", "{cfg2}"], "'moe.theta_ridge' must be >= 0"),
    (["eval-moe", "--model", "{notmodel}"], "not an HDF5 file"),
    (["eval-moe", "--model", "{mocapmodel}"], "not a 'train-moe' file"),
])
def test_errors_are_one_line(tmp_path, trained, args, message):
    (tmp_path / "bad.toml").write_text("[moe]\nexperts = 3\n")
    (tmp_path / "bad2.toml").write_text("[moe]\ntheta_ridge = -1.0\n")
    (tmp_path / "model.h5").write_text("not hdf5")
    subs = {"{cfg}": tmp_path / "bad.toml", "{cfg2}": tmp_path / "bad2.toml",
            "{notmodel}": tmp_path / "model.h5", "{mocapmodel}": trained / "mocap.h5"}
    args = [str(subs.get(a, a)) for a in args] + ["--mocap", str(trained / "mocap.h5")]
    r = monopose(*args, cwd=tmp_path)
    assert r.returncode != 0
    assert message in r.stderr
    assert "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "build" / "models").exists()


def test_train_limbs_writes_a_loadable_model(trained, tmp_path):
    from monopose_cli.artifacts import load_limb_model
    r = runner.invoke(app, ["train-limbs", "--config", TINY, "--mocap",
                            str(trained / "mocap.h5"), "--out", str(tmp_path / "b.h5")])
    assert r.exit_code == 0, r.output
    model, cfg = load_limb_model(tmp_path / "b.h5")
    assert model.weights.shape == (8, 18, 2) and cfg["action"] == "walking"
    from monopose_cli.artifacts import load_predictor
    from stages.errors import InputError
    with pytest.raises(InputError, match="not a 'train-moe' file"):
        load_predictor(tmp_path / "b.h5")
