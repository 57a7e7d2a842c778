"""``monopose export``: a run's 3D poses as a BVH file (Blender, MotionBuilder) and
its 15 markers as a CSV table.

Reads the pose vectors of a ``track`` artifact (dataset ``pose``) or of a
``predict-moe`` artifact (``moe.h5``, dataset ``expected``) and their ``markers3d``;
refuses a missing file, a file of another stage, unfinished frames and non-finite or
zero-norm poses with one line naming the file. Each output is written to a temporary
name in its folder and renamed into place, and only once every output is ready.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stages.body.skeleton import JOINTS, MARKER_NAMES, Y_DIM, forward_kinematics
from stages.bvh import bvh_text
from stages.errors import InputError

from .artifacts import atomic_path, open_artifact

#: ``--stage`` -> (the artifact's stage attribute, its default file name, pose dataset).
STAGES = {"track": ("track", "track.h5", "pose"),
          "moe": ("predict-moe", "moe.h5", "expected")}
DEFAULT_FPS = 30.0


@dataclass(frozen=True)
class Motion:
    """The poses of an artifact.

    Attributes
    ----------
    pose : ndarray of shape (T, 47)
        World pose vectors (metres).
    markers : ndarray of shape (T, 15, 3)
        World markers, millimetres.
    fps : float
    source : Path
    """

    pose: np.ndarray
    markers: np.ndarray
    fps: float
    source: Path


def resolve_input(run: Path | None, input_path: Path | None, stage: str) -> Path:
    """The artifact to export: ``--input``, else RUN itself if a file, else RUN/track.h5
    (RUN/moe.h5 for ``--stage moe``)."""
    if stage not in STAGES:
        raise InputError(f"--stage: expected one of {', '.join(STAGES)}, got '{stage}'")
    if input_path is not None:
        return input_path
    if run is None:
        raise InputError("export: give a run folder RUN/ or --input FILE")
    return run if run.is_file() else run / STAGES[stage][1]


def _fps(f, path: Path, fps_option: float | None) -> float:
    """``--fps`` if given, else the file's ``fps`` attribute, else its config's, else 30."""
    fps = fps_option
    if fps is None and "fps" in f.attrs:
        fps = f.attrs["fps"]
    if fps is None:
        try:
            fps = json.loads(f.attrs.get("config", "{}")).get("fps")
        except (ValueError, AttributeError):
            fps = None
    fps = DEFAULT_FPS if fps is None else fps
    try:
        fps = float(fps)
    except (TypeError, ValueError):
        raise InputError(f"{path}: fps {fps!r} is not a number") from None
    if not (math.isfinite(fps) and fps > 0):
        where = "--fps" if fps_option is not None else f"{path}: fps"
        raise InputError(f"{where}: must be a positive number, got {fps:g}")
    return fps


def _check_pose(pose: np.ndarray, path: Path, name: str) -> None:
    if pose.ndim != 2 or pose.shape[1] != Y_DIM or len(pose) == 0:
        raise InputError(f"{path}: '{name}' has shape {pose.shape}, expected (T, {Y_DIM})")
    bad = ~np.isfinite(pose).all(axis=1)
    if bad.any():
        raise InputError(f"{path}: '{name}' is not finite at {bad.sum()} frame(s), "
                         f"first frame {int(np.argmax(bad))}")
    theta = pose[:, 7:].reshape(len(pose), len(JOINTS), 4)
    quats = np.concatenate([pose[:, None, 3:7], theta], axis=1)     # (T, 11, 4)
    zero = (np.linalg.norm(quats, axis=2) < 1e-9).any(axis=1)
    if zero.any():
        raise InputError(f"{path}: '{name}' has a zero quaternion at frame "
                         f"{int(np.argmax(zero))}")


def _read_markers(f, path: Path, pose: np.ndarray) -> np.ndarray:
    """``markers3d`` (mm) if the file has it, else the forward kinematics of ``pose``."""
    if "markers3d" not in f:
        return forward_kinematics(pose).markers * 1000.0
    m = np.asarray(f["markers3d"][()], dtype=float)
    if m.shape != (len(pose), len(MARKER_NAMES), 3):
        raise InputError(f"{path}: 'markers3d' has shape {m.shape}, expected "
                         f"({len(pose)}, {len(MARKER_NAMES)}, 3)")
    if not np.isfinite(m).all():
        raise InputError(f"{path}: 'markers3d' is not finite")
    return m


def read_motion(path: Path, stage: str = "track", fps: float | None = None) -> Motion:
    """The poses, markers and frame rate of a ``track`` (or ``moe``) artifact.

    Parameters
    ----------
    path : Path
    stage : {"track", "moe"}
    fps : float or None
        Overrides the file's frame rate.
    """
    stage_attr, _, name = STAGES[stage]
    with open_artifact(path, stage_attr) as f:
        if name not in f:
            raise InputError(f"{path}: no '{name}' dataset")
        pose = np.asarray(f[name][()], dtype=float)
        _check_pose(pose, path, name)
        if "done" in f:
            done = np.asarray(f["done"][()], dtype=bool)
            if done.shape != (len(pose),) or not done.all():
                raise InputError(f"{path}: {int((~done).sum())} of {done.size} frames are "
                                 f"not done (finish the {stage_attr} stage first)")
        markers = _read_markers(f, path, pose)
        rate = _fps(f, path, fps)
    return Motion(pose=pose, markers=markers, fps=rate, source=Path(path))


def markers_csv_text(markers: np.ndarray, fps: float) -> str:
    """The marker table: ``frame,time_s,pelvis_x_mm,pelvis_y_mm,pelvis_z_mm,...``.

    Parameters
    ----------
    markers : ndarray of shape (T, 15, 3)
        World frame, millimetres, FORMATS.md marker order.
    fps : float

    Returns
    -------
    str
        A header line and one line per frame.
    """
    header = ["frame", "time_s"] + [f"{m}_{a}_mm" for m in MARKER_NAMES for a in "xyz"]
    lines = [",".join(header)]
    for i, row in enumerate(np.asarray(markers, dtype=float).reshape(len(markers), -1)):
        lines.append(f"{i},{i / fps:.6f}," + ",".join(f"{v:.4f}" for v in row))
    return "\n".join(lines) + "\n"


def _check_output(path: Path, option: str) -> None:
    if path.is_dir():
        raise InputError(f"{option}: {path} is a folder, expected a file name")


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` to a temporary file beside ``path``, then rename it into place."""
    try:
        with atomic_path(path) as tmp, open(tmp, "w", newline="\n") as fh:
            fh.write(text)
    except OSError as exc:
        raise InputError(f"{path}: cannot write ({exc.strerror})") from None


def run_export(input_path: Path, bvh: Path | None, csv: Path | None,
               stage: str = "track", fps: float | None = None) -> dict:
    """Export an artifact's motion; returns what was written.

    Returns
    -------
    dict
        ``frames``, ``fps``, ``input`` and the ``outputs`` written (paths as str).
    """
    if bvh is None and csv is None:
        raise InputError("export: give --bvh FILE and/or --csv FILE")
    if bvh is not None and csv is not None and bvh.resolve() == csv.resolve():
        raise InputError(f"--csv: {csv} is also the --bvh file")
    for path, option in ((bvh, "--bvh"), (csv, "--csv")):
        if path is not None:
            _check_output(path, option)
    motion = read_motion(input_path, stage, fps)
    texts = {}
    if bvh is not None:
        texts[bvh] = bvh_text(motion.pose, motion.fps)
    if csv is not None:
        texts[csv] = markers_csv_text(motion.markers, motion.fps)
    for path, text in texts.items():
        write_text_atomic(path, text)
    return {"frames": len(motion.pose), "fps": motion.fps, "input": str(input_path),
            "outputs": [str(p) for p in texts]}
