"""``monopose export``: the BVH read back by an independent reader gives the 15 markers,
the CSV holds markers3d, and bad input is refused in one line."""
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from monopose_cli import artifacts
from monopose_cli.app import app
from stages.body.skeleton import MARKER_NAMES, forward_kinematics, rest_pose, theta_slice
from stages.bvh import bvh_text
from stages.mocap import read_default_clips

runner = CliRunner()
CLIPS = ("humanoid3d_walk", "humanoid3d_spinkick", "humanoid3d_backflip",
         "humanoid3d_cartwheel")


@pytest.fixture(scope="module")
def clips():
    return {c.name: c.Y for c in read_default_clips() if c.name in CLIPS}


def write_artifact(path: Path, Y: np.ndarray, stage: str = "track", dataset: str = "pose",
                   config: dict | None = None, fps: float | None = None,
                   done: np.ndarray | None = None) -> Path:
    """A track.h5 (or moe.h5) of poses Y with their FK markers (mm)."""
    with artifacts.atomic_h5(path) as f:
        artifacts.stamp(f, stage, config or {}, "test")
        if fps is not None:
            f.attrs["fps"] = fps
        f.create_dataset(dataset, data=Y)
        m = forward_kinematics(np.nan_to_num(Y, nan=1.0)).markers * 1000
        f.create_dataset("markers3d", data=m.astype(np.float32))
        f.create_dataset("done", data=np.ones(len(Y), bool) if done is None else done)
    return path


# ------------------------------------------------------------ an independent reader
def parse_bvh(text: str):
    """(joints, frame_time, motion): joints in declaration order as dicts with name,
    parent (index or None), offset (3,), channels (names), first (column of the first
    channel), end (End Site offset or None); motion (T, C)."""
    tok = text.split()
    pos = 0
    joints = []
    n_channels = 0

    def take(expected=None):
        nonlocal pos
        t = tok[pos]
        pos += 1
        if expected is not None:
            assert t == expected, (t, expected, pos)
        return t

    def joint(parent):
        nonlocal n_channels
        j = {"name": take(), "parent": parent, "end": None}
        joints.append(j)
        me = len(joints) - 1
        take("{")
        take("OFFSET")
        j["offset"] = np.array([float(take()) for _ in range(3)])
        take("CHANNELS")
        n = int(take())
        j["channels"] = [take() for _ in range(n)]
        j["first"] = n_channels
        n_channels += n
        while True:
            t = take()
            if t == "JOINT":
                joint(me)
            elif t == "End":
                take("Site")
                take("{")
                take("OFFSET")
                j["end"] = np.array([float(take()) for _ in range(3)])
                take("}")
            else:
                assert t == "}", t
                return

    take("HIERARCHY")
    take("ROOT")
    joint(None)
    take("MOTION")
    take("Frames:")
    frames = int(take())
    take("Frame")
    take("Time:")
    frame_time = float(take())
    motion = np.array([float(t) for t in tok[pos:]]).reshape(frames, n_channels)
    return joints, frame_time, motion


def bvh_points(text: str) -> dict:
    """World origin of every joint and End Site (key ``NAME/end``), (T, 3) in the BVH's
    units, by the BVH rule: R = R_parent @ R_ch1 @ R_ch2 @ R_ch3 (channel order),
    origin = origin_parent + R_parent @ OFFSET."""
    joints, _, motion = parse_bvh(text)
    T = len(motion)
    rot, points = [], {}
    for j in joints:
        local = np.broadcast_to(np.eye(3), (T, 3, 3))
        origin = np.zeros((T, 3))
        for k, ch in enumerate(j["channels"]):
            v = motion[:, j["first"] + k]
            axis = ch[0].lower()
            if ch.endswith("position"):
                origin[:, "xyz".index(axis)] = v
            else:
                local = local @ Rotation.from_euler(axis.upper(), v[:, None], degrees=True).as_matrix()
        if j["parent"] is None:
            origin = origin + j["offset"]
            world = local
        else:
            parent_rot = rot[j["parent"]]
            origin = points[joints[j["parent"]]["name"]] + parent_rot @ j["offset"]
            world = parent_rot @ local
        rot.append(world)
        points[j["name"]] = origin
        if j["end"] is not None:
            points[j["name"] + "/end"] = origin + world @ j["end"]
    return points


#: Each marker's point in the BVH, written independently of stages.bvh.
WHERE = {"pelvis": "pelvis", "thorax": "neck", "head": "neck/end",
         "left_shoulder": "left_shoulder", "left_elbow": "left_elbow",
         "left_wrist": "left_elbow/end", "right_shoulder": "right_shoulder",
         "right_elbow": "right_elbow", "right_wrist": "right_elbow/end",
         "left_hip": "left_hip", "left_knee": "left_knee", "left_ankle": "left_knee/end",
         "right_hip": "right_hip", "right_knee": "right_knee",
         "right_ankle": "right_knee/end"}


def bvh_markers_mm(text: str) -> np.ndarray:
    """The 15 markers (T, 15, 3) in mm from a BVH in centimetres."""
    points = bvh_points(text)
    return np.stack([points[WHERE[m]] for m in MARKER_NAMES], axis=1) * 10.0


# ------------------------------------------------------------------------- tests
@pytest.mark.parametrize("name", CLIPS)
def test_bvh_gives_back_every_marker(clips, tmp_path, name):
    Y = clips[name][:20]
    write_artifact(tmp_path / "run" / "track.h5", Y, fps=60.0)
    r = runner.invoke(app, ["export", str(tmp_path / "run"), "--bvh", str(tmp_path / "o.bvh")])
    assert r.exit_code == 0, r.output
    assert "wrote" in r.output and "20 frames" in r.output
    text = (tmp_path / "o.bvh").read_text()
    with h5py.File(tmp_path / "run" / "track.h5") as f:
        truth = f["markers3d"][()]
    err = np.linalg.norm(bvh_markers_mm(text) - truth, axis=-1)
    assert err.shape == (20, 15)
    assert err.max() < 1.0, err.max()
    assert parse_bvh(text)[1] == pytest.approx(1 / 60)
    assert "Xposition Yposition Zposition" in text
    assert not list(tmp_path.glob("**/.*tmp*"))


def test_bvh_exact_through_gimbal_lock_and_random_rotations():
    rng = np.random.default_rng(3)
    Y = rest_pose(40)
    Y[:, :3] = rng.normal(0, 2, (40, 3))
    for k in range(11):
        Y[:, 3 + 4 * k: 7 + 4 * k] = Rotation.random(40, random_state=k).as_quat()[
            :, [3, 0, 1, 2]] * rng.uniform(0.5, 2, (40, 1))   # not unit: FK normalises
    # the middle angle at +-90 degrees: root YXZ (X), chest ZYX (Y), right shoulder XYZ (Y)
    for frame, sl, order, mid in ((0, slice(3, 7), "YXZ", 90), (1, slice(7, 11), "ZYX", -90),
                                  (2, theta_slice("right_shoulder"), "XYZ", 90)):
        r = Rotation.from_euler(order, [30, mid, 10], degrees=True)
        Y[frame, sl] = r.as_quat()[[3, 0, 1, 2]]
    err = np.linalg.norm(bvh_markers_mm(bvh_text(Y, 30)) - forward_kinematics(Y).markers * 1e3,
                         axis=-1)
    assert err.max() < 1e-3, err.max()


def test_bvh_angles_are_continuous(clips):
    Y = clips["humanoid3d_spinkick"]     # the root turns through +-180 degrees
    _, _, motion = parse_bvh(bvh_text(Y, 60))
    heading = motion[:, 3]
    assert np.ptp(heading) > 180
    assert np.abs(np.diff(motion[:, 3:], axis=0)).max() < 45


def test_csv_holds_markers3d(clips, tmp_path):
    Y = clips["humanoid3d_walk"][:20]
    write_artifact(tmp_path / "track.h5", Y, config={"fps": 25})
    r = runner.invoke(app, ["export", str(tmp_path), "--csv", str(tmp_path / "m.csv"),
                            "--bvh", str(tmp_path / "m.bvh")])
    assert r.exit_code == 0, r.output
    lines = (tmp_path / "m.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert header[:5] == ["frame", "time_s", "pelvis_x_mm", "pelvis_y_mm", "pelvis_z_mm"]
    assert header[-1] == "right_ankle_z_mm" and len(header) == 2 + 45
    table = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    with h5py.File(tmp_path / "track.h5") as f:
        truth = f["markers3d"][()]
    assert table.shape == (20, 47)
    np.testing.assert_array_equal(table[:, 0], np.arange(20))
    np.testing.assert_allclose(table[:, 1], np.arange(20) / 25, atol=1e-6)   # config fps
    np.testing.assert_allclose(table[:, 2:].reshape(20, 15, 3), truth, atol=1e-4)
    assert parse_bvh((tmp_path / "m.bvh").read_text())[1] == pytest.approx(1 / 25)


@pytest.mark.parametrize("attr_fps, option, frame_time", [
    (None, [], 1 / 30), (50.0, [], 1 / 50), (50.0, ["--fps", "24"], 1 / 24)])
def test_moe_file_and_frame_rate(clips, tmp_path, attr_fps, option, frame_time):
    Y = clips["humanoid3d_spinkick"][:20].astype(np.float32)
    write_artifact(tmp_path / "moe.h5", Y, stage="predict-moe", dataset="expected",
                   fps=attr_fps)
    r = runner.invoke(app, ["export", str(tmp_path), "--stage", "moe", "--bvh",
                            str(tmp_path / "o.bvh"), *option])
    assert r.exit_code == 0, r.output
    text = (tmp_path / "o.bvh").read_text()
    assert parse_bvh(text)[1] == pytest.approx(frame_time)
    err = np.linalg.norm(bvh_markers_mm(text) - forward_kinematics(Y).markers * 1e3, axis=-1)
    assert err.max() < 1.0
    r = runner.invoke(app, ["export", "--input", str(tmp_path / "moe.h5"), "--stage", "moe",
                            "--csv", str(tmp_path / "o.csv")])
    assert r.exit_code == 0, r.output


def monopose(*args, cwd):
    return subprocess.run([sys.executable, "-m", "monopose_cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd)


@pytest.mark.parametrize("case, args, message", [
    ("missing", ["export", "nowhere", "--bvh", "o.bvh"], "nowhere/track.h5: file not found"),
    ("no outputs", ["export", "run"], "give --bvh FILE and/or --csv FILE"),
    ("wrong stage", ["export", "run", "--stage", "moe", "--input", "run/track.h5", "--csv",
                     "o.csv"], "not a 'predict-moe' file"),
    ("not finite", ["export", "bad", "--bvh", "o.bvh", "--csv", "o.csv"],
     "bad/track.h5: 'pose' is not finite at 1 frame(s), first frame 3"),
    ("not done", ["export", "half", "--csv", "o.csv"], "half/track.h5: 2 of 5 frames"),
    ("bad stage", ["export", "run", "--stage", "nbp2d", "--csv", "o.csv"], "--stage:"),
])
def test_refusals_are_one_line(tmp_path, case, args, message):
    Y = rest_pose(5)
    write_artifact(tmp_path / "run" / "track.h5", Y)
    bad = Y.copy()
    bad[3, 10] = np.nan
    write_artifact(tmp_path / "bad" / "track.h5", bad)
    write_artifact(tmp_path / "half" / "track.h5", Y, done=np.array([1, 1, 0, 1, 0], bool))
    r = monopose(*args, cwd=tmp_path)
    assert r.returncode != 0
    assert message in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "o.bvh").exists() and not (tmp_path / "o.csv").exists()


def test_help():
    r = runner.invoke(app, ["export", "--help"])
    assert r.exit_code == 0 and "--bvh" in r.output and "--stage" in r.output
