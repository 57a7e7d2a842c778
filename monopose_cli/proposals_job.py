"""``monopose proposals``: the I/O around :mod:`stages.proposals`.

Reads and checks the video, camera and (optional) background, estimates the
background from the video when none is given, optionally fits the per-part colour
model from a first silhouette-only pass over a few frames, then runs
:func:`stages.proposals.proposals_from_features` over every frame with
:func:`monopose_cli.runner.run_per_frame` into ``RUN/proposals.h5``.

Also :func:`proposal_accuracy` (the benchmark figure against a truth file) and
:func:`draw_proposals` (an overlay PNG).
"""
from __future__ import annotations

import contextlib
import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import cv2
import h5py
import numpy as np

from stages.body.camera import Camera, load_camera
from stages.body.skeleton import N_PARTS, PART_NAMES
from stages.body.state2d import endpoints_from_states, part_corners_of
from stages.errors import InputError
from stages.features import compute_features, estimate_background, foreground_options
from stages.proposals import (ColourModel, ProposalConfig, fit_colour_model,
                              proposals_from_features)

from . import artifacts
from .runner import run_per_frame

STAGE = "proposals"
OUT_NAME = "proposals.h5"


# ---------------------------------------------------------------------- inputs
@dataclass(frozen=True)
class VideoInfo:
    """What the checks found out about a video: frames, size and frame rate (0 when the
    file does not say)."""

    path: Path
    n_frames: int
    width: int
    height: int
    fps: float = 0.0


def probe_video(path: Path, camera: Camera, max_sample: int = 25
                ) -> tuple[VideoInfo, np.ndarray]:
    """Check a video against its camera and count its frames.

    Returns
    -------
    info : VideoInfo
    sample : ndarray of shape (k, H, W, 3), uint8
        Up to ``max_sample`` evenly spaced frames (for the background estimate); none
        with ``max_sample`` 0 (each is a seek, ~20 ms an MJPG frame).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: video file not found")
    with _quiet_stderr():   # OpenCV's readers print about files they cannot parse
        return _probe(path, camera, max_sample)


@contextlib.contextmanager
def _quiet_stderr():
    """Silence file descriptor 2 (C-level stderr) for the duration.

    OpenCV's AVI/MJPG parser writes e.g. "Unexpected element. Expected: LIST. Got: JUNK."
    straight to stderr when a file is truncated or not a video; the checks turn that
    into one InputError line, so the noise must not reach the user.
    """
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):      # no usable fd 2: nothing to silence
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


def _probe(path: Path, camera: Camera, max_sample: int) -> tuple[VideoInfo, np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise InputError(f"{path}: not a video OpenCV can read")
        ok, first = cap.read()
        if not ok or first is None:
            raise InputError(f"{path}: not a video OpenCV can read, or it has no frames")
        h, w = first.shape[:2]
        if (w, h) != (camera.width, camera.height):
            raise InputError(f"{path}: frames are {w}x{h} but the camera is "
                             f"{camera.width}x{camera.height}")
        fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        n = 1
        while cap.grab():
            n += 1
    finally:
        cap.release()
    fps = fps if np.isfinite(fps) and 0 < fps <= 1000 else 0.0
    info = VideoInfo(path, n, w, h, fps)
    if max_sample <= 0:
        return info, np.zeros((0, h, w, 3), np.uint8)
    idx = np.unique(np.linspace(0, n - 1, min(n, max_sample)).round().astype(int))
    return info, read_frames(path, idx.tolist())


def read_frames(path: Path, frames: list[int]) -> np.ndarray:
    """Frames ``frames`` (increasing) of a video, shape (len(frames), H, W, 3) uint8.

    Seeks to each run of consecutive frames (exact for intra-frame codecs such as
    MJPG) and reads through it.
    """
    cap = cv2.VideoCapture(str(path))
    out, pos = [], -1
    try:
        for i in frames:
            if i != pos:
                cap.set(cv2.CAP_PROP_POS_FRAMES, i)
                pos = i
            ok, img = cap.read()
            if not ok:
                raise InputError(f"{path}: cannot read frame {i}")
            out.append(img)
            pos += 1
    finally:
        cap.release()
    return np.stack(out)


def load_background(path: Path, info: VideoInfo) -> np.ndarray:
    """A background image (H, W, 3) uint8 of the video's size."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: background image not found")
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise InputError(f"{path}: not an image OpenCV can read")
    if img.shape[:2] != (info.height, info.width):
        raise InputError(f"{path}: background is {img.shape[1]}x{img.shape[0]} but the video "
                         f"is {info.width}x{info.height}")
    return img


# ---------------------------------------------------------------------- compute
@dataclass(frozen=True)
class ProposalTask:
    """The per-chunk computation the runner hands to its workers (picklable)."""

    video: Path
    background: np.ndarray
    camera: Camera
    config: ProposalConfig
    colour: ColourModel | None = None

    def __call__(self, frames: list[int]) -> dict[str, np.ndarray]:
        imgs = read_frames(self.video, frames)
        st = np.empty((len(frames), N_PARTS, self.config.n_keep, 5), np.float32)
        sc = np.empty((len(frames), N_PARTS, self.config.n_keep), np.float32)
        fg_px = np.empty(len(frames), np.int32)
        masks = np.empty((len(frames), *mask_shape(self.camera)), np.uint8)
        for k, img in enumerate(imgs):
            feats = compute_features(img, self.background)
            st[k], sc[k] = proposals_from_features(feats, self.camera, self.config,
                                                   self.colour)
            fg_px[k] = int(np.count_nonzero(feats.fg > self.config.fg_min))
            masks[k] = pack_mask(feats.fg > MASK_THRESHOLD)
        return {"states": st, "scores": sc, "foreground_px": fg_px,
                "foreground_mask": masks}


#: ``proposals.h5`` keeps each frame's foreground p(fg) > this, bit-packed (dataset
#: ``foreground_mask``): the tracker's silhouette (chamfer.fg_threshold) without
#: computing the foreground again.
MASK_THRESHOLD = 0.5


def mask_shape(camera: Camera) -> tuple[int, int]:
    """The shape of one frame's bit-packed mask: (H, ceil(W / 8)) bytes."""
    return camera.height, (camera.width + 7) // 8


def pack_mask(mask: np.ndarray) -> np.ndarray:
    """A bool mask (H, W) as bits, 8 pixels a byte along each row (H, ceil(W / 8))."""
    return np.packbits(mask, axis=-1)


def unpack_mask(packed: np.ndarray, width: int) -> np.ndarray:
    """The bool mask (..., H, width) of :func:`pack_mask`'s bytes (..., H, ceil(W / 8))."""
    return np.unpackbits(packed, axis=-1, count=width).astype(bool)


def foreground_masks(run_dir: Path, threshold: float) -> Path | None:
    """``RUN/proposals.h5`` when it keeps every frame's foreground mask at ``threshold``
    (``foreground_mask``, bit-packed: the same pixels as ``p(fg) > threshold`` computed
    again, which a later stage then skips); None for proposals made before the masks
    were kept, or at another threshold."""
    path = Path(run_dir) / OUT_NAME
    try:
        with h5py.File(path, "r") as f:
            d = f.get("foreground_mask")
            ok = d is not None and d.attrs.get("threshold") == threshold
    except OSError:
        return None
    return path if ok else None


def read_masks(path: Path, frames: list[int]) -> np.ndarray:
    """The bool foreground masks (n, H, W) of ``frames`` (increasing) from
    :func:`foreground_masks`' file."""
    with h5py.File(path, "r") as f:
        d = f["foreground_mask"]
        return unpack_mask(d[np.asarray(frames)], int(d.attrs["width"]))


def learn_colour(video: Path, background: np.ndarray, camera: Camera,
                 config: ProposalConfig, n_frames: int) -> ColourModel:
    """First pass (§4.2 colour): silhouette-only proposals on a few frames; the pixels
    under each part's top proposals give its Lab Gaussian."""
    idx = np.unique(np.linspace(0, n_frames - 1, min(n_frames, config.colour_frames))
                    .round().astype(int))
    labs, fgs, states = [], [], []
    for img in read_frames(video, idx.tolist()):
        feats = compute_features(img, background)
        st, _ = proposals_from_features(feats, camera, config)
        labs.append(feats.lab), fgs.append(feats.fg), states.append(st[:, :3])
    return fit_colour_model(labs, fgs, states, weight=config.colour_weight)


def run_proposals(video: Path, camera_path: Path, out_dir: Path,
                  background_path: Path | None = None,
                  config: ProposalConfig = ProposalConfig(), jobs: int = -1,
                  force: bool = False, progress: bool = True) -> dict:
    """``RUN/proposals.h5``: states (T, 10, n_keep, 5) and scores (T, 10, n_keep), the
    foreground pixel counts (T,) and masks (T, H, ceil(W / 8), bit-packed).

    Every input is checked before anything is written.
    """
    video, out_dir = Path(video), Path(out_dir)
    camera = load_camera(camera_path)
    info, sample = probe_video(video, camera)
    if background_path is not None:
        background = load_background(background_path, info)
        inputs = artifacts.file_hash(video, camera_path, background_path)
    else:
        background = estimate_background(sample)
        inputs = artifacts.file_hash(video, camera_path)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"--out: {out_dir} exists and is not a folder")
    cfg = {"proposals": config.to_dict(),
           "background": "file" if background_path is not None else "estimated",
           "foreground": foreground_options()}   # a change of them re-runs every stage
    write_run_inputs(out_dir, video, camera_path, background, cfg["background"])
    colour = None
    if config.colour_weight > 0:
        colour = learn_colour(video, background, camera, config, info.n_frames)
    task = ProposalTask(video, background, camera, config, colour)
    n = config.n_keep
    out = run_per_frame(out_dir / OUT_NAME, STAGE, cfg, inputs, info.n_frames, task,
                        {"states": ((N_PARTS, n, 5), np.float32),
                         "scores": ((N_PARTS, n), np.float32),
                         "foreground_px": ((), np.int32),
                         "foreground_mask": (mask_shape(camera), np.uint8)},
                        jobs=jobs, progress=progress, force=force,
                        attrs={"foreground_mask": {"threshold": MASK_THRESHOLD,
                                                   "width": camera.width}},
                        compressed=("foreground_mask",))
    absent = frames_without_person(out, config.min_person_px)
    if absent:
        print(f"{out}: no person found in {len(absent)} of {info.n_frames} frames: "
              f"{format_frames(absent)}", file=sys.stderr)
    return {"out": str(out), "frames": info.n_frames, "no_person": absent}


def person_mask(proposals_path: Path, min_person_px: int | None = None) -> np.ndarray:
    """Per frame (T,), whether the frame shows a person: at least ``min_person_px``
    foreground pixels (default: the proposals' own config)."""
    with h5py.File(proposals_path, "r") as f:
        if "foreground_px" not in f:
            return np.ones(len(f["done"]), bool)
        if min_person_px is None:
            min_person_px = recorded_config(f).min_person_px
        return f["foreground_px"][()] >= min_person_px


def recorded_config(f: h5py.File) -> ProposalConfig:
    """The ProposalConfig an open proposals.h5 was made with (:meth:`ProposalConfig.from_dict`)."""
    return ProposalConfig.from_dict(json.loads(f.attrs["config"]).get("proposals", {}))


def read_proposal_config(path: Path) -> ProposalConfig:
    """The ProposalConfig recorded in the proposals.h5 at ``path``."""
    with h5py.File(path, "r") as f:
        return recorded_config(f)


def frames_without_person(proposals_path: Path, min_person_px: int | None = None
                          ) -> list[int]:
    return np.flatnonzero(~person_mask(proposals_path, min_person_px)).tolist()


def format_frames(frames: list[int], limit: int = 20) -> str:
    """'3, 4, 17' (the first ``limit`` of them, then '...')."""
    text = ", ".join(str(t) for t in frames[:limit])
    return text + (", ..." if len(frames) > limit else "")


INPUTS_NAME = "inputs.json"
BACKGROUND_NAME = "background.png"


def write_run_inputs(out_dir: Path, video: Path, camera_path: Path, background: np.ndarray,
                     source: str) -> None:
    """``RUN/inputs.json`` (the video and camera of the run) and ``RUN/background.png``
    (the background the features use, given or estimated), for the later stages."""
    with artifacts.atomic_path(out_dir / BACKGROUND_NAME) as tmp:
        cv2.imwrite(str(tmp), background)
    with artifacts.atomic_path(out_dir / INPUTS_NAME) as tmp:
        tmp.write_text(json.dumps({"video": str(Path(video).resolve()),
                                   "camera": str(Path(camera_path).resolve()),
                                   "background": BACKGROUND_NAME,
                                   "background_source": source}, indent=1))


def check_frame_count(path: Path, n_frames: int, info: VideoInfo) -> None:
    """An artifact at ``path`` with ``n_frames`` frames belongs to the run's video."""
    if n_frames != info.n_frames:
        raise InputError(f"{path}: {n_frames} frames but the video has {info.n_frames}")


def _run_inputs(run_dir: Path) -> dict:
    p = Path(run_dir) / INPUTS_NAME
    if not p.is_file():
        raise InputError(f"{run_dir}: no {INPUTS_NAME}: run `monopose proposals` first")
    try:
        d = json.loads(p.read_text())
        d["camera"], d["video"]
    except (ValueError, KeyError, TypeError):
        raise InputError(f"{p}: not a run's inputs file (needs video and camera)") from None
    return d


def read_run_camera(run_dir: Path) -> Camera:
    """The camera of a run folder (the camera.json its inputs.json names)."""
    return load_camera(_run_inputs(run_dir)["camera"])


def read_run_inputs(run_dir: Path) -> tuple[Path, Camera, np.ndarray, VideoInfo]:
    """The video path, camera, background and video info of a run folder."""
    d = _run_inputs(run_dir)
    camera = load_camera(d["camera"])
    info, _ = probe_video(Path(d["video"]), camera, max_sample=0)   # checked, counted
    return Path(d["video"]), camera, load_background(Path(run_dir) / d["background"], info), info


# ---------------------------------------------------------------------- evaluation
def proposal_accuracy(run_dir: Path, truth_path: Path) -> dict:
    """How close the proposals come to the true part states.

    The error of a proposal is the mean distance (px) of its two axis endpoints to
    the true ones. "best": for each frame and part the proposal nearest the truth
    (the best single proposal); "top": the top-scored proposal.

    Returns
    -------
    dict with ``best_px``, ``top_px`` (means over frames and parts),
    ``best_px_per_part``, ``top_px_per_part`` (dicts by part name), ``frames``.
    """
    with artifacts.open_artifact(Path(run_dir) / OUT_NAME, STAGE) as f:
        states, scores = f["states"][()].astype(float), f["scores"][()].astype(float)
    with h5py.File(truth_path, "r") as f:
        X = f["X"][()].astype(float)
    if X.shape[0] != states.shape[0]:
        raise InputError(f"{truth_path}: {X.shape[0]} frames, proposals have "
                         f"{states.shape[0]}")
    ends = endpoints_from_states(states.transpose(0, 2, 1, 3))          # (T, n, 10, 2, 2)
    true = endpoints_from_states(X)[:, None]                             # (T, 1, 10, 2, 2)
    err = np.linalg.norm(ends - true, axis=-1).mean(-1)                  # (T, n, 10)
    best = err.min(1)                                                    # (T, 10)
    top = np.take_along_axis(err, scores.argmax(2)[:, None, :], axis=1)[:, 0]  # (T, 10)
    return {"frames": int(len(X)), "best_px": float(best.mean()), "top_px": float(top.mean()),
            "best_px_per_part": dict(zip(PART_NAMES, best.mean(0).round(2).tolist())),
            "top_px_per_part": dict(zip(PART_NAMES, top.mean(0).round(2).tolist()))}


# ---------------------------------------------------------------------- drawing
PART_COLOURS = ((255, 255, 255), (0, 255, 255), (255, 80, 0), (255, 180, 0), (0, 0, 255),
                (0, 140, 255), (0, 255, 0), (150, 255, 0), (255, 0, 255), (160, 0, 255))


def draw_proposals(frame: np.ndarray, states: np.ndarray, top: int = 3,
                   truth: np.ndarray | None = None) -> np.ndarray:
    """The frame with the ``top`` proposals of each part drawn (colour per part, the
    best thickest), and the true states in thin grey if given."""
    img = frame.copy()
    if truth is not None:
        for p in range(N_PARTS):
            cv2.polylines(img, [part_corners_of(truth[p], p).round().astype(np.int32)], True,
                          (128, 128, 128), 1, cv2.LINE_AA)
    for k in reversed(range(top)):
        for p in range(N_PARTS):
            cv2.polylines(img, [part_corners_of(states[p, k], p).round().astype(np.int32)], True,
                          PART_COLOURS[p], 2 if k == 0 else 1, cv2.LINE_AA)
    return img


def legend(img: np.ndarray) -> np.ndarray:
    """Part names in their colours down the left edge."""
    for p, name in enumerate(PART_NAMES):
        cv2.putText(img, name, (5, 15 + 14 * p), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                    PART_COLOURS[p], 1, cv2.LINE_AA)
    return img


def write_json(path: Path, data: dict) -> None:
    Path(path).write_text(json.dumps(data, indent=1))
