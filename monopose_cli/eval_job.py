"""``monopose eval RUN/ --truth truth.h5``: the errors of a run's stages against the
truth, and the figures of the paper's §7.

For each stage present in the run folder:

- ``nbp2d.h5`` (``map/markers2d``): the 2D error in pixels against the truth
  ``markers2d`` (skipped, with a note, when the truth file has none);
- ``moe.h5`` (``markers3d``, the markers of E[Y|X]) and ``track.h5`` (``markers3d``):
  the absolute, pelvis-relative and Procrustes errors in millimetres
  (:func:`stages.evaluate.error_summary`).

Figures go into ``RUN/figures/``: ``eval_per_frame.png`` (Fig. 6: per-frame error of
each stage), ``eval_overlay.png`` (Fig. 8: video frames with the projected estimate)
and, on request, ``eval_overlay.avi`` (the overlay on every frame). Every input is
checked before anything is written.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import h5py
import numpy as np

from stages.body.camera import Camera
from stages.body.skeleton import MARKER_INDEX, MARKER_NAMES
from stages.errors import InputError
from stages.evaluate import error_summary, mirror_invariant_errors_2d

from . import artifacts
from .proposals_job import INPUTS_NAME, read_run_camera, read_run_inputs
from .track_job import read_radius_scale

#: The marker sets ``--markers`` accepts (only FORMATS.md's 15 markers).
SUPPORTED_MARKERS = (15,)
#: Artifact file, its stage attribute and the dataset eval reads, per stage.
STAGE_FILES = {"nbp2d": ("nbp2d.h5", "nbp2d", "map/markers2d"),
               "moe": ("moe.h5", "predict-moe", "markers3d"),
               "track": ("track.h5", "track", "markers3d")}
FIGURES_DIR = "figures"
PER_FRAME_NAME = "eval_per_frame.png"
OVERLAY_NAME = "eval_overlay.png"
OVERLAY_VIDEO_NAME = "eval_overlay.avi"
#: Keys of each stage's entry in the JSON report (with ``image_px`` of moe and track and
#: ``mirror_px`` of nbp2d where known).
JSON_KEYS = {"nbp2d": ("mean_px", "per_marker_px", "per_frame_px"),
             "moe": ("mean_mm", "rel_mm", "pa_mm", "per_marker_mm", "per_frame_mm"),
             "track": ("mean_mm", "rel_mm", "pa_mm", "per_marker_mm", "per_frame_mm")}

#: The stick figure over the 15 markers: (from, to) marker pairs.
BONES = tuple((MARKER_INDEX[a], MARKER_INDEX[b]) for a, b in (
    ("pelvis", "thorax"), ("thorax", "head"),
    ("thorax", "left_shoulder"), ("left_shoulder", "left_elbow"), ("left_elbow", "left_wrist"),
    ("thorax", "right_shoulder"), ("right_shoulder", "right_elbow"),
    ("right_elbow", "right_wrist"),
    ("pelvis", "left_hip"), ("left_hip", "left_knee"), ("left_knee", "left_ankle"),
    ("pelvis", "right_hip"), ("right_hip", "right_knee"), ("right_knee", "right_ankle")))
#: BGR colours of the estimate's left side, right side and centre, and of the truth.
LEFT_BGR, RIGHT_BGR, CENTRE_BGR = (255, 200, 0), (0, 140, 255), (0, 255, 255)
TRUTH_BGR = (255, 0, 255)


# ---------------------------------------------------------------------- inputs
@dataclass
class Truth:
    """The true markers of a sequence.

    Attributes
    ----------
    markers : ndarray of shape (T, 15, 3)
        Millimetres, world frame.
    markers2d : ndarray of shape (T, 15, 2) or None
        Pixels, when the truth file has them.
    fps : float or None
    """

    path: Path
    markers: np.ndarray
    markers2d: np.ndarray | None
    fps: float | None


def check_marker_set(n_markers: int) -> None:
    """Refuse any marker set but FORMATS.md's 15 markers."""
    if n_markers not in SUPPORTED_MARKERS:
        raise InputError(f"--markers: only the 15-marker set of FORMATS.md is supported, "
                         f"got {n_markers}")


def _decode_names(value) -> list[str] | None:
    """A ``names`` attribute (JSON text, or an array of strings) as a list, or None."""
    if value is None:
        return None
    if isinstance(value, bytes):
        value = value.decode("utf-8", "replace")
    if isinstance(value, str):
        try:
            value = json.loads(value)
        except json.JSONDecodeError:
            return None
    try:
        return [v.decode() if isinstance(v, bytes) else str(v) for v in value]
    except TypeError:
        return None


def check_names(path: Path, what: str, value) -> None:
    """Refuse a ``names`` attribute that is not MARKER_NAMES, in that order."""
    names = _decode_names(value)
    if names is None:
        raise InputError(f"{path}: '{what}' has no readable 'names' attribute (the JSON list "
                         "of the 15 marker names of FORMATS.md)")
    if names != list(MARKER_NAMES):
        if len(names) != len(MARKER_NAMES):
            raise InputError(f"{path}: '{what}' names {len(names)} markers, expected the 15 "
                             "of FORMATS.md")
        i = next(k for k, (a, b) in enumerate(zip(names, MARKER_NAMES)) if a != b)
        raise InputError(f"{path}: '{what}' marker {i} is named '{names[i]}', expected "
                         f"'{MARKER_NAMES[i]}' (FORMATS.md order)")


def _array(f: h5py.File, path: Path, name: str, tail: tuple) -> np.ndarray:
    """Dataset ``name`` of shape (T, *tail), finite, as float64."""
    if name not in f or not isinstance(f[name], h5py.Dataset):
        raise InputError(f"{path}: no dataset '{name}' (T x {' x '.join(map(str, tail))})")
    arr = f[name][()]
    if arr.ndim != 1 + len(tail) or arr.shape[1:] != tail or len(arr) == 0:
        raise InputError(f"{path}: '{name}' has shape {arr.shape}, expected "
                         f"(T, {', '.join(map(str, tail))})")
    try:
        arr = arr.astype(float)
    except (TypeError, ValueError):
        raise InputError(f"{path}: '{name}' is not numeric") from None
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{path}: '{name}' has non-finite values")
    return arr


def read_truth(path: Path | str) -> Truth:
    """A FORMATS.md truth file: ``markers`` (T, 15, 3) mm with the 15 ``names``, and the
    optional ``markers2d`` (T, 15, 2) px and ``fps``."""
    path = Path(path)
    with artifacts.open_h5(path, "truth file") as f:
        markers = _array(f, path, "markers", (len(MARKER_NAMES), 3))
        check_names(path, "markers", f["markers"].attrs.get("names", f.attrs.get("names")))
        markers2d = None
        if "markers2d" in f:
            markers2d = _array(f, path, "markers2d", (len(MARKER_NAMES), 2))
            if len(markers2d) != len(markers):
                raise InputError(f"{path}: 'markers2d' has {len(markers2d)} frames, "
                                 f"'markers' {len(markers)}")
        fps = f.attrs.get("fps")
    return Truth(path, markers, markers2d, _positive(fps))


def _positive(value) -> float | None:
    """A positive finite number from an attribute, else None."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return v if np.isfinite(v) and v > 0 else None


def read_stage(run_dir: Path, stage: str) -> np.ndarray | None:
    """The evaluated dataset of one stage's artifact, or None if the run has none.

    Returns
    -------
    ndarray of shape (T, 15, 2) (nbp2d, px) or (T, 15, 3) (moe, track; mm), or None
    """
    name, stage_attr, dataset = STAGE_FILES[stage]
    path = Path(run_dir) / name
    if not path.exists():
        return None
    tail = (len(MARKER_NAMES), 2 if stage == "nbp2d" else 3)
    with artifacts.open_artifact(path, stage_attr) as f:
        arr = _array(f, path, dataset, tail)
        if "names" in f[dataset].attrs:
            check_names(path, dataset, f[dataset].attrs["names"])
        done = f["done"][()] if "done" in f else None
    if done is None or len(done) != len(arr) or not np.all(done):
        raise InputError(f"{path}: not every frame is done; finish the {stage_attr} stage "
                         "first")
    return arr


def read_run(run_dir: Path, truth: Truth) -> dict[str, np.ndarray]:
    """The stages present in a run folder, each checked against the truth's frames."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputError(f"{run_dir}: run folder not found")
    found = {}
    for stage in STAGE_FILES:
        arr = read_stage(run_dir, stage)
        if arr is None:
            continue
        if len(arr) != len(truth.markers):
            raise InputError(f"{truth.path}: {len(truth.markers)} frames but "
                             f"{run_dir / STAGE_FILES[stage][0]} has {len(arr)}")
        found[stage] = arr
    if not found:
        raise InputError(f"{run_dir}: no nbp2d.h5, moe.h5 or track.h5 to evaluate")
    return found


# ---------------------------------------------------------------------- metrics
def errors_2d(estimate_px: np.ndarray, truth_px: np.ndarray) -> dict:
    """The 2D error of markers (T, 15, 2) in pixels.

    Returns
    -------
    dict with ``mean_px`` (float), ``per_marker_px`` (name -> px), ``per_frame_px``
    (list of T floats) and ``mirror_px``, the mean error up to a left/right exchange
    (:func:`stages.evaluate.mirror_invariant_errors_2d`).
    """
    e = np.linalg.norm(np.asarray(estimate_px, float) - np.asarray(truth_px, float), axis=-1)
    return {"mean_px": float(e.mean()),
            "per_marker_px": {n: float(v) for n, v in zip(MARKER_NAMES, e.mean(0))},
            "per_frame_px": e.mean(1).tolist(),
            "mirror_px": float(mirror_invariant_errors_2d(estimate_px, truth_px).mean())}


def stage_metrics(stages: dict[str, np.ndarray], truth: Truth) -> tuple[dict, list[str]]:
    """The error summary of each stage and notes about what was skipped."""
    results, notes = {}, []
    for stage, est in stages.items():
        if stage == "nbp2d":
            if truth.markers2d is None:
                notes.append(f"nbp2d: skipped, {truth.path} has no markers2d")
                continue
            results[stage] = errors_2d(est, truth.markers2d)
        else:
            results[stage] = error_summary(est, truth.markers)
    return results, notes


def add_image_errors(run_dir: Path, stages: dict[str, np.ndarray], truth: Truth,
                     results: dict) -> list[str]:
    """``image_px`` of the 3D stages: the mean 2D error (px) of their markers projected
    into the run's camera against the truth's markers2d, comparable with nbp2d's
    ``mean_px`` (how well the 3D result explains the video). Returns notes."""
    three = [s for s in ("moe", "track") if s in results]
    if not three or truth.markers2d is None:
        return []
    try:
        camera = read_run_camera(run_dir)
    except InputError as e:
        return [f"no image_px: {e}"]
    for s in three:
        results[s]["image_px"] = errors_2d(project_mm(camera, stages[s]),
                                           truth.markers2d)["mean_px"]
    return []


# ---------------------------------------------------------------------- figures
def plot_per_frame(results: dict, path: Path, title: str) -> Path:
    """Fig. 6 style: per-frame absolute error of the 3D stages (mm), the 2D error of
    nbp2d (px) and the per-marker absolute error (mm), one panel each as present."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    three = [s for s in ("moe", "track") if s in results]
    panels = (["3d"] if three else []) + (["2d"] if "nbp2d" in results else []) \
        + (["markers"] if three else [])
    fig, axes = plt.subplots(len(panels), 1, figsize=(10, 3.5 * len(panels)), squeeze=False)
    for ax, panel in zip(axes[:, 0], panels):
        if panel == "3d":
            for s in three:
                r = results[s]
                ax.plot(r["per_frame_mm"], lw=0.8, label=f"{s}: abs {r['mean_mm']:.0f} mm, "
                        f"rel {r['rel_mm']:.0f} mm, PA {r['pa_mm']:.0f} mm")
            ax.set_ylabel("absolute error (mm)")
            ax.set_title(title)
        elif panel == "2d":
            r = results["nbp2d"]
            ax.plot(r["per_frame_px"], lw=0.8, color="C2",
                    label=f"nbp2d map/markers2d: {r['mean_px']:.1f} px")
            ax.set_ylabel("2D error (px)")
            if not three:
                ax.set_title(title)
        else:
            width = 0.8 / len(three)
            x = np.arange(len(MARKER_NAMES))
            for i, s in enumerate(three):
                ax.bar(x + i * width, [results[s]["per_marker_mm"][n] for n in MARKER_NAMES],
                       width, label=s)
            ax.set_xticks(x + 0.4 - width / 2)
            ax.set_xticklabels(MARKER_NAMES, rotation=45, ha="right", fontsize=8)
            ax.set_ylabel("absolute error (mm)")
        if panel != "markers":
            ax.set_xlabel("frame")
        ax.legend(fontsize=8)
    fig.tight_layout()
    try:
        with artifacts.atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=100, format="png")
    finally:
        plt.close(fig)
    return path


def overlay_frames(n_frames: int, step: int = 10, max_tiles: int = 12) -> list[int]:
    """The frames of the overlay grid: every ``step``-th, thinned evenly to at most
    ``max_tiles``."""
    frames = np.arange(0, n_frames, step)
    if len(frames) > max_tiles:
        frames = frames[np.unique(np.linspace(0, len(frames) - 1, max_tiles).round()
                                  .astype(int))]
    return frames.tolist()


def draw_skeleton(img: np.ndarray, points: np.ndarray, colours: tuple | None = None,
                  thickness: int = 2) -> np.ndarray:
    """Draw the stick figure of 15 marker pixels (15, 2) on ``img`` in place.

    ``colours`` None draws left limbs, right limbs and the centre line in their own
    colours; a BGR triple draws everything in it. Segments with a non-finite end (a
    marker behind the camera) are left out.
    """
    pts = np.clip(points, -1e5, 1e5)
    for a, b in BONES:
        if not (np.all(np.isfinite(points[a])) and np.all(np.isfinite(points[b]))):
            continue
        if colours is not None:
            c = colours
        else:
            name = MARKER_NAMES[b]
            c = LEFT_BGR if name.startswith("left") else RIGHT_BGR \
                if name.startswith("right") else CENTRE_BGR
        cv2.line(img, tuple(int(round(v)) for v in pts[a]),
                 tuple(int(round(v)) for v in pts[b]), c, thickness, cv2.LINE_AA)
    return img


def overlay_frame(img: np.ndarray, estimate_px: np.ndarray, truth_px: np.ndarray | None,
                  label: str) -> np.ndarray:
    """A copy of a video frame with the truth (thin, magenta) and the estimate (thick,
    left/right coloured) stick figures and a label."""
    out = img.copy()
    draw_skeleton(out, estimate_px, None, 2)
    if truth_px is not None:
        draw_skeleton(out, truth_px, TRUTH_BGR, 1)
    if label:
        put_label(out, label)
    return out


def put_label(img: np.ndarray, text: str, scale: float = 0.5) -> None:
    """White text on a black strip in the top-left corner of ``img``, in place."""
    (w, h), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    cv2.rectangle(img, (0, 0), (w + 8, h + base + 8), (0, 0, 0), -1)
    cv2.putText(img, text, (4, h + 4), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1,
                cv2.LINE_AA)


def crop_boxes(points: np.ndarray, width: int, height: int, margin: float = 0.3,
               pad: int = 16) -> np.ndarray:
    """One crop size for every frame, centred on each frame's person.

    Parameters
    ----------
    points : ndarray of shape (n, P, 2)
        Pixels of the figures drawn in each of n frames (NaN allowed).
    width, height : int
        The image size.

    Returns
    -------
    ndarray of shape (n, 4), int
        x0, y0, x1, y1 of each crop, inside the image; the whole image for a frame
        with no finite point.
    """
    ok = np.all(np.isfinite(points), axis=-1)
    lo = np.array([np.min(p[k], axis=0) if k.any() else [0, 0] for p, k in zip(points, ok)])
    hi = np.array([np.max(p[k], axis=0) if k.any() else [width, height]
                   for p, k in zip(points, ok)])
    ext = (hi - lo).max(axis=0) * (1 + margin) + pad
    ch = int(min(height, max(ext[1], 4 * ext[0] / 3)))           # 3:4 tiles for a person
    cw = int(min(width, max(ext[0], 3 * ch / 4)))
    centre = (lo + hi) / 2
    x0 = np.clip(np.round(centre[:, 0] - cw / 2), 0, width - cw).astype(int)
    y0 = np.clip(np.round(centre[:, 1] - ch / 2), 0, height - ch).astype(int)
    return np.stack([x0, y0, x0 + cw, y0 + ch], axis=1)


def tile_grid(tiles: list[np.ndarray], columns: int = 6, tile_height: int = 240
              ) -> np.ndarray:
    """Images of one size (H, W, 3) scaled to ``tile_height`` and laid out in a grid of
    at most ``columns`` columns, with rows as full as possible."""
    h, w = tiles[0].shape[:2]
    scale = tile_height / h
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    small = [cv2.resize(t, size, interpolation=cv2.INTER_AREA) for t in tiles]
    rows = math.ceil(len(small) / columns)
    columns = math.ceil(len(small) / rows)                    # balanced rows
    small += [np.zeros_like(small[0])] * (rows * columns - len(small))
    return np.vstack([np.hstack(small[r * columns:(r + 1) * columns]) for r in range(rows)])


def _write_image(path: Path, img: np.ndarray) -> Path:
    with artifacts.atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), img):
            raise InputError(f"{path}: cannot write the image")
    return path


def iter_video(path: Path):
    """The frames (H, W, 3) uint8 of a video, in order."""
    cap = cv2.VideoCapture(str(path))
    try:
        while True:
            ok, img = cap.read()
            if not ok:
                return
            yield img
    finally:
        cap.release()


@dataclass
class Overlay:
    """What the overlays draw: the run's video and the estimate and truth in pixels.

    Attributes
    ----------
    estimate_px : ndarray of shape (T, 15, 2)
    truth_px : ndarray of shape (T, 15, 2) or None
    source : str
        Which stage the estimate is ("track", "moe" or "nbp2d").
    """

    video: Path
    estimate_px: np.ndarray
    truth_px: np.ndarray | None
    source: str
    fps: float


def prepare_overlay(run_dir: Path, stages: dict[str, np.ndarray], truth: Truth
                    ) -> Overlay:
    """Project the best available estimate (track, else moe, else nbp2d's 2D) into the
    run's camera; check the video has the truth's frames."""
    video, camera, _, info = read_run_inputs(run_dir)
    if info.n_frames != len(truth.markers):
        raise InputError(f"{video}: {info.n_frames} frames but {truth.path} has "
                         f"{len(truth.markers)}")
    source = next(s for s in ("track", "moe", "nbp2d") if s in stages)
    est = stages[source] if source == "nbp2d" else project_mm(camera, stages[source])
    fps = truth.fps or _positive(getattr(info, "fps", None)) or 25.0
    return Overlay(video, est, truth.markers2d, source, fps)


def project_mm(camera: Camera, markers_mm: np.ndarray) -> np.ndarray:
    """Pixels (T, 15, 2) of world markers (T, 15, 3) in millimetres."""
    return camera.project(np.asarray(markers_mm, float) / 1000.0)


def _label(ov: Overlay, t: int) -> str:
    return f"frame {t}  {ov.source}" + ("  (magenta: truth)" if ov.truth_px is not None else "")


def write_overlay_grid(ov: Overlay, path: Path) -> Path:
    """Fig. 8: a grid of frames (every 10th, at most 12) with the estimate drawn."""
    from .proposals_job import read_frames
    frames = overlay_frames(len(ov.estimate_px))
    imgs = read_frames(ov.video, frames)
    pts = ov.estimate_px[frames]
    if ov.truth_px is not None:
        pts = np.concatenate([pts, ov.truth_px[frames]], axis=1)
    boxes = crop_boxes(pts, imgs.shape[2], imgs.shape[1])
    tiles = []
    for t, img, (x0, y0, x1, y1) in zip(frames, imgs, boxes):
        tile = overlay_frame(img, ov.estimate_px[t],
                             None if ov.truth_px is None else ov.truth_px[t], "")
        tile = np.ascontiguousarray(tile[y0:y1, x0:x1])
        tile = cv2.resize(tile, (round(240 * tile.shape[1] / tile.shape[0]), 240),
                          interpolation=cv2.INTER_AREA)
        put_label(tile, f"{t}")
        tiles.append(tile)
    grid = tile_grid(tiles)
    legend = np.zeros((28, grid.shape[1], 3), np.uint8)
    put_label(legend, f"{ov.source} estimate: blue left, orange right"
              + ("; magenta: truth" if ov.truth_px is not None else ""), 0.55)
    return _write_image(path, np.vstack([legend, grid]))


def write_overlay_video(ov: Overlay, path: Path) -> Path:
    """The overlay on every frame, as an MJPG AVI."""
    writer = None
    with artifacts.atomic_path(path) as tmp:
        try:
            n = 0
            for t, img in enumerate(iter_video(ov.video)):
                if t >= len(ov.estimate_px):
                    break
                if writer is None:
                    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"MJPG"),
                                             ov.fps, (img.shape[1], img.shape[0]))
                    if not writer.isOpened():
                        raise InputError(f"{path}: cannot open an MJPG video writer")
                writer.write(overlay_frame(img, ov.estimate_px[t],
                                           None if ov.truth_px is None else ov.truth_px[t],
                                           _label(ov, t)))
                n += 1
        finally:
            if writer is not None:
                writer.release()
        if n != len(ov.estimate_px):
            raise InputError(f"{ov.video}: could read only {n} of {len(ov.estimate_px)} "
                             "frames")
    return path


# ---------------------------------------------------------------------- the job
def evaluate_run(run_dir: Path | str, truth_path: Path | str, n_markers: int = 15,
                 figures: bool = True, video: bool = False) -> dict:
    """Evaluate every stage of a run folder against a truth file.

    Parameters
    ----------
    run_dir : path
        A run folder with any of nbp2d.h5, moe.h5, track.h5 (and inputs.json for the
        overlays).
    truth_path : path
        A FORMATS.md truth file with the run's frames.
    n_markers : int
        The marker set; only 15 is supported.
    figures : bool
        Write ``eval_per_frame.png`` and (if the run has inputs.json)
        ``eval_overlay.png`` into RUN/figures/.
    video : bool
        Also write ``eval_overlay.avi`` (needs the run's inputs.json and video).

    Returns
    -------
    dict
        ``nbp2d`` (mean_px, per_marker_px, per_frame_px), ``moe`` and ``track``
        (:func:`stages.evaluate.error_summary`) for the stages present, and ``info``
        (run, truth, frames, figures, notes).
    """
    check_marker_set(n_markers)
    run_dir = Path(run_dir)
    truth = read_truth(truth_path)
    stages = read_run(run_dir, truth)
    results, notes = stage_metrics(stages, truth)
    notes += add_image_errors(run_dir, stages, truth, results)
    if "track" in results:      # the body width the tracker measured and used
        results["track"].update(read_radius_scale(run_dir / STAGE_FILES["track"][0]))
    if not results:
        raise InputError(f"{truth.path}: has no markers2d, and nbp2d.h5 is the only stage "
                         f"in {run_dir}")
    overlay = None
    if video and not (run_dir / INPUTS_NAME).is_file():
        raise InputError(f"--video: {run_dir} has no {INPUTS_NAME} (the run's video and "
                         "camera)")
    if (figures or video) and (run_dir / INPUTS_NAME).is_file():
        overlay = prepare_overlay(run_dir, stages, truth)
    elif figures:
        notes.append(f"no overlay figure: {run_dir} has no {INPUTS_NAME}")
    written = []
    fig_dir = run_dir / FIGURES_DIR
    if figures:
        written.append(plot_per_frame(results, fig_dir / PER_FRAME_NAME,
                                      f"{run_dir.name}: error per frame against "
                                      f"{truth.path.name}"))
        if overlay is not None:
            written.append(write_overlay_grid(overlay, fig_dir / OVERLAY_NAME))
    if video:
        written.append(write_overlay_video(overlay, fig_dir / OVERLAY_VIDEO_NAME))
    results["info"] = {"run": str(run_dir), "truth": str(truth.path),
                       "frames": int(len(truth.markers)), "stages": list(stages),
                       "figures": [str(p) for p in written], "notes": notes}
    return results


def json_report(results: dict) -> dict:
    """The ``--json`` object: per evaluated stage its JSON_KEYS, and ``info``."""
    extra = ("image_px", "mirror_px", "radius_scale", "measured_radius_scale")
    out = {s: {k: results[s][k] for k in keys + extra if k in results[s]}
           for s, keys in JSON_KEYS.items() if s in results}
    out["info"] = results["info"]
    return out


def format_table(results: dict) -> str:
    """The results as a text table (3D stages in mm, nbp2d in px), then the notes and
    the figures."""
    info = results["info"]
    lines = [f"eval {info['run']} against {info['truth']} ({info['frames']} frames, "
             "15 markers)"]
    three = [s for s in ("moe", "track") if s in results]
    if three:
        lines.append(f"{'stage':<8}{'abs mm':>9}{'rel mm':>9}{'PA mm':>9}{'2D px':>9}")
        for s in three:
            r = results[s]
            px = f"{r['image_px']:9.1f}" if "image_px" in r else f"{'-':>9}"
            lines.append(f"{s:<8}{r['mean_mm']:9.1f}{r['rel_mm']:9.1f}{r['pa_mm']:9.1f}{px}")
    if "radius_scale" in results.get("track", {}):
        r = results["track"]
        measured = (f"measured {r['measured_radius_scale']:.2f} x the model's, "
                    if "measured_radius_scale" in r else "")
        lines.append(f"{'':<8}body width: {measured}tracked with {r['radius_scale']:.2f}")
    if "nbp2d" in results:
        r = results["nbp2d"]
        lines.append(f"{'nbp2d':<8}{r['mean_px']:9.1f} px (2D, map/markers2d; "
                     f"{r['mirror_px']:.1f} px up to a left/right exchange)")
    lines += [f"note: {n}" for n in info["notes"]]
    lines += [f"figure: {p}" for p in info["figures"]]
    return "\n".join(lines)
