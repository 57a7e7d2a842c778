"""The mocap stage: DeepMimic clips into pose vectors Y (paper §3).

A clip file is JSON with a ``Frames`` list; each row is (FORMATS.md)::

    [dt, root_pos(3), root_quat(4, w x y z), chest(4), neck(4), right_hip(4),
     right_knee(1), right_ankle(4), right_shoulder(4), right_elbow(1), left_hip(4),
     left_knee(1), left_ankle(4), left_shoulder(4), left_elbow(1)]

The 1-DOF knee and elbow angles become quaternions about the joint's z axis; the
ankles are not part of the 10-cylinder body and are dropped from Y.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .body import quaternion as quat
from .body.skeleton import JOINTS, Y_DIM, theta_slice
from .errors import InputError

ROW_LENGTH = 44
#: Columns of each row: name -> (start, width).
ROW_LAYOUT = {"dt": (0, 1), "root_pos": (1, 3), "root_quat": (4, 4), "chest": (8, 4),
              "neck": (12, 4), "right_hip": (16, 4), "right_knee": (20, 1),
              "right_ankle": (21, 4), "right_shoulder": (25, 4), "right_elbow": (29, 1),
              "left_hip": (30, 4), "left_knee": (34, 1), "left_ankle": (35, 4),
              "left_shoulder": (39, 4), "left_elbow": (43, 1)}
QUATERNION_FIELDS = ("root_quat", "chest", "neck", "right_hip", "right_ankle",
                     "right_shoulder", "left_hip", "left_ankle", "left_shoulder")

#: The train/test split of FORMATS.md: clip name -> (action, split).
SPLIT = {
    "humanoid3d_walk": ("walking", "train"), "walker/0walk_forward": ("walking", "train"),
    "walker/turn_left0": ("walking", "train"), "walker/turn_right0": ("walking", "train"),
    "walker/turn_left1": ("walking", "test"), "walker/turn_right1": ("walking", "test"),
    "humanoid3d_dance_a": ("dancing", "train"), "humanoid3d_spin": ("dancing", "train"),
    "humanoid3d_spinkick": ("dancing", "train"), "humanoid3d_kick": ("dancing", "train"),
    "humanoid3d_punch": ("dancing", "train"), "humanoid3d_jump": ("dancing", "train"),
    "humanoid3d_dance_b": ("dancing", "test"),
}
ACTIONS = ("walking", "dancing")


@dataclass
class Clip:
    """One mocap clip.

    Attributes
    ----------
    name : str
        e.g. ``"walker/turn_left1"``.
    action : str
        ``walking``, ``dancing`` or ``other``.
    split : str
        ``train``, ``test`` or ``none`` (not in the FORMATS.md table).
    fps : float
    Y : ndarray of shape (T, 47)
        Pose vectors (paper §3).
    source : str
        The file it was read from.
    """

    name: str
    action: str
    split: str
    fps: float
    Y: np.ndarray
    source: str = ""


def motions_dir() -> Path:
    """The folder of DeepMimic clips shipped in the pybullet package."""
    try:
        import pybullet_data
    except ImportError:
        raise InputError("pybullet is not installed: the embedded mocap clips come with "
                         "it (pip install pybullet)") from None
    return Path(pybullet_data.getDataPath()) / "data" / "motions"


def default_clip_paths() -> dict[str, Path]:
    """Clip name -> path for ``humanoid3d_*.txt`` and ``walker/*.txt`` in pybullet_data."""
    root = motions_dir()
    files = sorted(root.glob("humanoid3d_*.txt")) + sorted((root / "walker").glob("*.txt"))
    return {p.relative_to(root).with_suffix("").as_posix(): p for p in files}


def clip_path(name: str) -> Path:
    """Path of an embedded clip by name, or an error listing the known names."""
    paths = default_clip_paths()
    if name not in paths:
        raise InputError(f"--clip: unknown clip '{name}' (known: {', '.join(paths)})")
    return paths[name]


def rows_to_poses(rows: np.ndarray) -> np.ndarray:
    """Pose vectors Y (T, 47) from validated clip rows (T, 44)."""
    T = rows.shape[0]
    Y = np.zeros((T, Y_DIM))
    col = lambda f: rows[:, ROW_LAYOUT[f][0]:ROW_LAYOUT[f][0] + ROW_LAYOUT[f][1]]
    Y[:, 0:3] = col("root_pos")
    Y[:, 3:7] = quat.align_signs(quat.normalise(col("root_quat")))
    for j in JOINTS:
        v = col(j)
        q = quat.about_z(v[:, 0]) if v.shape[1] == 1 else quat.normalise(v)
        Y[:, theta_slice(j)] = quat.align_signs(q)
    return Y


def validate_rows(data: object, path: Path) -> np.ndarray:
    """Check a parsed clip and return its rows as an array of shape (T, 44).

    Raises
    ------
    InputError
        Naming the file, the frame and the problem.
    """
    if not isinstance(data, dict) or "Frames" not in data:
        raise InputError(f"{path}: not a DeepMimic clip (no 'Frames' list)")
    frames = data["Frames"]
    if not isinstance(frames, list) or len(frames) == 0:
        raise InputError(f"{path}: 'Frames' is empty or not a list")
    rows = np.zeros((len(frames), ROW_LENGTH))
    for i, row in enumerate(frames):
        if not isinstance(row, list) or len(row) != ROW_LENGTH:
            n = len(row) if isinstance(row, list) else type(row).__name__
            raise InputError(f"{path}: frame {i}: row has {n} values, expected {ROW_LENGTH}")
        try:
            rows[i] = np.asarray(row, dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"{path}: frame {i}: row has non-numeric values") from None
    bad = ~np.isfinite(rows)
    if bad.any():
        i, c = np.argwhere(bad)[0]
        raise InputError(f"{path}: frame {i}: non-finite value in column {c}")
    for field in QUATERNION_FIELDS:
        s, w = ROW_LAYOUT[field]
        norms = np.linalg.norm(rows[:, s:s + w], axis=1)
        if np.any(norms < 1e-6):
            i = int(np.argmax(norms < 1e-6))
            raise InputError(f"{path}: frame {i}: zero quaternion for '{field}'")
    if np.any(rows[:, 0] < 0):
        i = int(np.argmax(rows[:, 0] < 0))
        raise InputError(f"{path}: frame {i}: negative frame duration dt")
    return rows


def frame_rate(rows: np.ndarray, path: Path) -> float:
    """Frames per second from the rows' durations (the median positive dt)."""
    dt = rows[:, 0][rows[:, 0] > 0]
    if dt.size == 0:
        raise InputError(f"{path}: every frame duration dt is zero")
    return float(1.0 / np.median(dt))


def read_clip(path: Path | str, name: str | None = None, action: str | None = None) -> Clip:
    """Read and validate one clip file.

    Parameters
    ----------
    path : the clip file
    name : the clip's name; default the file's stem
    action : overrides the action of the FORMATS.md table (clips given by path)
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: clip file not found")
    try:
        data = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{path}: not valid JSON ({exc.__class__.__name__}: {exc})") from None
    rows = validate_rows(data, path)
    name = name or path.stem
    table_action, split = SPLIT.get(name, ("other", "none"))
    if action is not None and action != table_action:
        split = "train" if name not in SPLIT else split
        table_action = action
    return Clip(name=name, action=table_action, split=split, fps=frame_rate(rows, path),
                Y=rows_to_poses(rows), source=str(path))


def read_default_clips() -> list[Clip]:
    """All embedded clips (humanoid3d_* and walker/*) with the FORMATS.md split."""
    return [read_clip(p, name=n) for n, p in default_clip_paths().items()]
