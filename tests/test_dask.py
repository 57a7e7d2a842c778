"""The dask backend: per-frame work on a dask.distributed cluster gives exactly the
results of one job in this process; bad --backend / --scheduler options are one-line
errors naming the option, raised before anything is written."""
import subprocess
import sys

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from conftest import render_clip

from monopose_cli import runner as runner_mod
from monopose_cli.app import app
from stages.errors import MonoposeError

distributed = pytest.importorskip("distributed")
runner = CliRunner()


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    d = tmp_path_factory.mktemp("dask") / "seq"
    render_clip(d, "walker/turn_left1", 8)
    return d


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as c:
        yield c


def _proposals(seq, out, *extra):
    r = runner.invoke(app, ["proposals", str(seq / "video.avi"), "--camera",
                            str(seq / "camera.json"), "--background",
                            str(seq / "background.png"), "--out", str(out), "--quiet",
                            *extra])
    assert r.exit_code == 0, (r.output, r.exception)
    with h5py.File(out / "proposals.h5") as f:
        return f["states"][()], f["scores"][()], f["done"][()]


def test_proposals_on_a_dask_cluster_equal_one_job(seq, cluster, tmp_path):
    states1, scores1, _ = _proposals(seq, tmp_path / "one", "--jobs", "1")
    with distributed.Client(cluster) as client, \
            distributed.get_task_stream(client) as stream:
        states, scores, done = _proposals(seq, tmp_path / "dask", "--backend", "dask",
                                          "--scheduler", cluster.scheduler_address)
    assert len(states1) >= 9 and done.all()          # two chunks of frames
    assert np.array_equal(states, states1) and np.array_equal(scores, scores1)
    ran = [t for t in stream.data if "_run_chunk" in str(t["key"])]
    assert ran, "no chunk ran on the cluster"


COMMANDS = {
    "proposals": lambda d: ["proposals", str(d / "video.avi"), "--camera",
                            str(d / "camera.json"), "--out", str(d / "run")],
    "nbp2d": lambda d: ["nbp2d", str(d / "run")],
    "predict-moe": lambda d: ["predict-moe", str(d / "run")],
    "track": lambda d: ["track", str(d / "run")],
    "infer": lambda d: ["infer", str(d / "video.avi"), "--camera", str(d / "camera.json"),
                        "--out", str(d / "run"), "--models", str(d / "models"),
                        "--mocap", str(d / "mocap.h5")],
}


@pytest.mark.parametrize("command", sorted(COMMANDS))
@pytest.mark.parametrize("options, message", [
    (["--backend", "dask"], "--scheduler: give the address of the dask scheduler"),
    (["--backend", "spark"], "--backend: unknown backend 'spark' (expected loky or dask)"),
    (["--scheduler", "tcp://127.0.0.1:8786"], "--scheduler: only used with --backend dask"),
])
def test_bad_backend_options_are_one_line_errors(tmp_path, command, options, message):
    (tmp_path / "run").mkdir()
    r = runner.invoke(app, COMMANDS[command](tmp_path) + options)
    assert isinstance(r.exception, MonoposeError), (r.output, r.exception)
    assert message in str(r.exception) and "\n" not in str(r.exception)
    assert [p.name for p in tmp_path.rglob("*")] == ["run"]     # nothing written


def test_an_unreachable_scheduler_is_a_one_line_error(seq, tmp_path, monkeypatch):
    import socket
    with socket.socket() as s:                       # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setattr(runner_mod, "CONNECT_TIMEOUT", "1s")
    r = runner.invoke(app, [
        "proposals", str(seq / "video.avi"), "--camera", str(seq / "camera.json"), "--out",
        str(tmp_path / "run"), "--backend", "dask", "--scheduler", f"tcp://127.0.0.1:{port}"])
    assert isinstance(r.exception, MonoposeError), (r.output, r.exception)
    msg = str(r.exception)
    assert msg.startswith(f"--scheduler: cannot reach the dask scheduler at "
                          f"tcp://127.0.0.1:{port}") and "\n" not in msg
    assert not (tmp_path / "run").exists()


def test_the_error_line_of_the_command(tmp_path):
    r = subprocess.run([sys.executable, "-m", "monopose_cli", "nbp2d", str(tmp_path),
                        "--backend", "dask"], capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "error: --scheduler: give the address of the dask scheduler (e.g. tcp://HOST:8786) "
        "with --backend dask"]
