"""Labelled frames (``--labels FILE``): a user's 2D markers on some frames of the video.

The 2D stage learns each part's colour from them (§4.2's colour model, instead of a
silhouette-only first pass), and the view sequence keeps their left and right (a
silhouette hardly tells a pose from its left/right-exchanged reading; one labelled
frame settles it for the stretch of video that continuity links to it).

The file is JSON, the markers in pixels of the video, in FORMATS.md's order::

    {"names": ["pelvis", "thorax", ..., "right_ankle"],      (optional; checked)
     "frames": [{"frame": 0, "markers2d": [[x, y], ..., null, ...]}, ...]}

A marker not seen may be ``null``; a part whose two markers are not both given keeps
the whole person's colour.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stages.body.skeleton import MARKER_NAMES
from stages.errors import InputError


@dataclass(frozen=True)
class Labels:
    """Labelled frames.

    Attributes
    ----------
    frames : ndarray of shape (L,), int      the labelled frames, ascending
    markers2d : ndarray of shape (L, 15, 2)  their markers (px), NaN where not given
    digest : str                             the file's content hash (artifact inputs)
    """

    frames: np.ndarray
    markers2d: np.ndarray
    digest: str


def _marker(path: Path, t: int, i: int, value) -> list[float]:
    if value is None:
        return [np.nan, np.nan]
    ok = isinstance(value, (list, tuple)) and len(value) == 2 and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)
        for v in value)
    if not ok:
        raise InputError(f"{path}: frame {t}, marker {MARKER_NAMES[i]}: expected [x, y] "
                         f"(finite pixels) or null, got {json.dumps(value)}")
    return [float(value[0]), float(value[1])]


def read_labels(path: Path, n_frames: int) -> Labels:
    """The labelled frames of ``path`` for a video of ``n_frames`` frames; refuses
    (InputError, one line naming the file) anything else."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise InputError(f"{path}: cannot read the labels file ({e.strerror})") from None
    try:
        doc = json.loads(raw)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: not JSON ({e})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("frames"), list) \
            or not doc["frames"]:
        raise InputError(f"{path}: expected an object with a non-empty list 'frames' of "
                         f"{{\"frame\": t, \"markers2d\": [[x, y] x 15]}}")
    if "names" in doc and list(doc["names"]) != list(MARKER_NAMES):
        raise InputError(f"{path}: 'names' must be the 15 markers in FORMATS.md's order "
                         f"({', '.join(MARKER_NAMES)})")
    frames, markers = [], []
    for entry in doc["frames"]:
        t = entry.get("frame") if isinstance(entry, dict) else None
        if not isinstance(t, int) or isinstance(t, bool) or not 0 <= t < n_frames:
            raise InputError(f"{path}: every entry needs a 'frame' in 0..{n_frames - 1} "
                             f"(the video's frames), got {json.dumps(t)}")
        if t in frames:
            raise InputError(f"{path}: frame {t} is labelled twice")
        m = entry.get("markers2d")
        if not isinstance(m, list) or len(m) != len(MARKER_NAMES):
            raise InputError(f"{path}: frame {t}: 'markers2d' must list the "
                             f"{len(MARKER_NAMES)} markers")
        frames.append(t)
        markers.append([_marker(path, t, i, v) for i, v in enumerate(m)])
    order = np.argsort(frames)
    marks = np.array(markers, float)[order]
    if np.all(np.isnan(marks)):
        raise InputError(f"{path}: no marker is given")
    return Labels(np.array(frames, int)[order], marks, hashlib.sha256(raw).hexdigest()[:16])


def write_labels(path: Path, frames, markers2d: np.ndarray) -> None:
    """A labels file of the markers (L, 15, 2) of ``frames`` (NaN: null), e.g. from a
    truth.h5's ``markers2d``."""
    doc = {"names": list(MARKER_NAMES),
           "frames": [{"frame": int(t), "markers2d": [None if np.isnan(p).any() else
                                                      [float(p[0]), float(p[1])] for p in m]}
                      for t, m in zip(frames, np.asarray(markers2d, float))]}
    Path(path).write_text(json.dumps(doc, indent=1))
