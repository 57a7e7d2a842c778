"""``monopose render``: a mocap clip into a sequence folder (FORMATS.md).

``background.png`` is the empty scene (no person, no distractors, no illumination
change, no sensor noise) passed through the video's MJPG codec once.

The folder is rendered into a hidden temporary folder next to the target and
renamed into place only when every file is complete, so a killed render never
leaves a folder that looks finished; a previous render in the target is replaced
atomically.
"""
from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import json
import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from stages import mocap, render
from stages.body.camera import Camera, load_camera
from stages.body.skeleton import MARKER_NAMES, forward_kinematics
from stages.errors import InputError, MonoposeError

from . import artifacts

SEQUENCE_FILES = ("video.avi", "background.png", "camera.json", "truth.h5")
DEFAULT_SIZE = (640, 480)
#: Default placement of the camera: degrees from the walking direction, degrees
#: above the horizon, metres from the mean root position.
CAMERA_DEFAULTS = {"azimuth": 45.0, "elevation": 10.0, "distance": 5.0}


def say(msg: str) -> None:
    """A progress message or warning on stderr (stdout is kept for results)."""
    print(msg, file=sys.stderr, flush=True)


# ---------------------------------------------------------------------- inputs
@dataclass(frozen=True)
class Motion:
    """The poses to render.

    Attributes
    ----------
    name : str
    Y : ndarray of shape (T, 47)
    fps : float
    source : str
        The clip file.
    """

    name: str
    Y: np.ndarray
    fps: float
    source: str


def load_motion(clip: str, fps: float | None = None, loops: int = 1) -> Motion:
    """An embedded clip by name (or a DeepMimic clip file), looped and resampled."""
    if not isinstance(loops, int) or loops < 1:
        raise InputError(f"--loops: must be a positive integer, got {loops!r}")
    if fps is not None and not (np.isfinite(fps) and 1 <= fps <= 1000):
        raise InputError(f"--fps: must be between 1 and 1000, got {fps!r}")
    path = Path(clip)
    if path.suffix and path.is_file():
        c = mocap.read_clip(path)
    else:
        c = mocap.read_clip(mocap.clip_path(clip), name=clip)
    Y = render.loop_clip(c.Y, loops)
    rate = c.fps
    if fps is not None:
        Y, rate = render.resample(Y, c.fps, fps), float(fps)
    return Motion(name=c.name, Y=Y, fps=rate, source=c.source)


def parse_size(text: str | None) -> tuple[int, int] | None:
    """``"WxH"`` -> (W, H)."""
    if text is None:
        return None
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise InputError(f"--size: expected WIDTHxHEIGHT, e.g. 640x480, got '{text}'") from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise InputError(f"--size: width and height must be 16..8192, got '{text}'")
    return w, h


def choose_camera(Y: np.ndarray, camera_file: Path | None, azimuth: float | None,
                  elevation: float | None, distance: float | None,
                  size: tuple[int, int] | None) -> Camera:
    """The camera file, or the default camera placed relative to the clip's path
    (``azimuth``, ``elevation``, ``distance`` already resolved, see
    :data:`CAMERA_DEFAULTS`)."""
    if camera_file is not None:
        given = [n for n, v in (("--azimuth", azimuth), ("--elevation", elevation),
                                ("--distance", distance)) if v is not None]
        if given:
            raise InputError(f"{given[0]}: not allowed with --camera (the camera file "
                             "places the camera)")
        cam = load_camera(camera_file)
        if size is not None and size != (cam.width, cam.height):
            raise InputError(f"--size: {size[0]}x{size[1]} differs from the camera file's "
                             f"{cam.width}x{cam.height} ({camera_file})")
        return cam
    if not np.isfinite(azimuth):
        raise InputError(f"--azimuth: must be a number of degrees, got {azimuth}")
    if not (np.isfinite(elevation) and -89 <= elevation <= 89):
        raise InputError(f"--elevation: must be in [-89, 89] degrees, got {elevation}")
    if not (np.isfinite(distance) and 0.1 <= distance <= 1000):
        raise InputError(f"--distance: must be between 0.1 and 1000 metres, got {distance}")
    w, h = size or DEFAULT_SIZE
    return render.default_camera(Y, azimuth, elevation, distance, w, h)


def check_framing(Y: np.ndarray, camera: Camera, camera_name: str) -> list[str]:
    """Refuse a camera that sees no part of the person; warnings if partly outside."""
    fr = render.framing(forward_kinematics(Y).points, camera)
    if not fr.any_in_view.any():
        raise InputError(f"{camera_name}: the camera sees no part of the person in any "
                         "frame")
    warnings = []
    if not fr.all_in_view.all():
        n = int((~fr.all_in_view).sum())
        none = int((~fr.any_in_view).sum())
        warnings.append(f"warning: the person is partly outside the image in {n} of "
                        f"{len(Y)} frames" + (f" (entirely in {none})" if none else ""))
    return warnings


def check_out_folder(out: Path) -> None:
    """The target must be new, empty, or a previous sequence folder (which is replaced)."""
    if out.exists() and not out.is_dir():
        raise InputError(f"--out: {out} exists and is not a folder")
    if out.is_dir():
        other = sorted(p.name for p in out.iterdir() if p.name not in SEQUENCE_FILES)
        if other:
            raise InputError(f"--out: {out} holds other files ({', '.join(other[:3])}), "
                             "not a sequence folder; choose a new or empty folder")


# ---------------------------------------------------------------------- writing
@contextlib.contextmanager
def staged_folder(out: Path):
    """Yield a hidden temporary folder next to ``out``; on success move it into place
    (replacing a previous ``out`` atomically), on failure remove it."""
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.rendering-{os.getpid()}-{time.time_ns() % 10**9}")
    tmp.mkdir()    # honours the umask, unlike mkdtemp's 0700
    try:
        yield tmp
        replace_folder(tmp, out)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


_RENAME_EXCHANGE = 2


def _exchange(a: Path, b: Path) -> bool:
    """Atomically swap two paths (Linux renameat2 RENAME_EXCHANGE); False if unsupported."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    AT_FDCWD = -100
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                   ctypes.c_uint]
    return fn(AT_FDCWD, os.fsencode(a), AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0


def replace_folder(new: Path, out: Path) -> None:
    """Move folder ``new`` to ``out``. An existing ``out`` is swapped out atomically
    where the system allows it (else renamed aside first) and then deleted."""
    if not out.exists():
        os.rename(new, out)
        return
    if not _exchange(new, out):
        old = out.with_name(f".{out.name}.old-{os.getpid()}")
        os.rename(out, old)
        os.rename(new, out)
        new = old
    shutil.rmtree(new, ignore_errors=True)


def open_video(path: Path, camera: Camera, fps: float, quality: int) -> cv2.VideoWriter:
    """An MJPG AVI writer (OpenCV's own MJPEG encoder)."""
    writer = cv2.VideoWriter(str(path), cv2.CAP_OPENCV_MJPEG, cv2.VideoWriter_fourcc(*"MJPG"),
                             float(fps), (camera.width, camera.height))
    if not writer.isOpened():
        raise MonoposeError(f"{path}: OpenCV cannot write an MJPG video here")
    writer.set(cv2.VIDEOWRITER_PROP_QUALITY, float(quality))
    return writer


def check_video(path: Path, frames: int, camera: Camera) -> None:
    """Read the video back: the frame count and size must be right."""
    cap = cv2.VideoCapture(str(path))
    try:
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        size = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
    finally:
        cap.release()
    if n != frames or size != (camera.width, camera.height):
        raise MonoposeError(f"{path}: reads back as {n} frames of {size[0]}x{size[1]}, "
                            f"expected {frames} of {camera.width}x{camera.height}")


def through_codec(image: np.ndarray, scratch: Path, camera: Camera, fps: float,
                  quality: int) -> np.ndarray:
    """``image`` (H, W, 3) as the video codec returns it (encoded and decoded by the
    same MJPG writer), so that background.png has the video's compression (chroma
    subsampling, quantisation), as a plate grabbed from the camera would."""
    writer = open_video(scratch, camera, fps, quality)
    writer.write(image)
    writer.release()
    cap = cv2.VideoCapture(str(scratch))
    ok, decoded = cap.read()
    cap.release()
    scratch.unlink()
    if not ok:
        raise MonoposeError(f"{scratch}: cannot read back the encoded background")
    return decoded


def write_truth(path: Path, truth: render.Truth, fps: float, config: dict,
                inputs_hash: str) -> None:
    """``truth.h5`` (FORMATS.md): markers in mm, their projections and visibility,
    the true 2D states X, the view of each frame and the poses."""
    with artifacts.atomic_h5(path) as f:
        artifacts.stamp(f, "render", config, inputs_hash)
        f.attrs["fps"] = float(fps)
        d = f.create_dataset("markers", data=(truth.markers * 1000.0).astype(np.float32))
        d.attrs["names"] = json.dumps(list(MARKER_NAMES))
        d.attrs["units"] = "mm"
        d = f.create_dataset("markers2d", data=truth.markers2d.astype(np.float32))
        d.attrs["units"] = "px"
        f.create_dataset("visible", data=truth.visible.astype(bool))
        d = f.create_dataset("X", data=truth.X.astype(np.float64))
        d.attrs["layout"] = "per part (PART_NAMES order): u, v, phi, s, f"
        d = f.create_dataset("view", data=truth.view.astype(np.int32))
        d.attrs["definition"] = ("round(relative azimuth / 45 deg) mod 8; relative azimuth "
                                 "= angle about +Y of the body's facing direction from the "
                                 "direction person->camera; 0 facing the camera, 2 right "
                                 "side, 4 back, 6 left side")
        d = f.create_dataset("pose", data=truth.pose.astype(np.float64))
        d.attrs["layout"] = "Xi(3) Gamma(4, wxyz) theta(10x4)"
        f.create_dataset("done", data=np.ones(len(truth.pose), bool))


def write_frames(path: Path, renderer: render.SequenceRenderer, camera: Camera,
                 fps: float, quality: int) -> float:
    """Render every frame into ``path``; the seconds it took."""
    writer = open_video(path, camera, fps, quality)
    t0 = time.perf_counter()
    try:
        for frame in renderer.frames():
            writer.write(frame.image)
    finally:
        writer.release()
    return time.perf_counter() - t0


# ---------------------------------------------------------------------- the job
def render_sequence(clip: str, out: Path, config: render.RenderConfig = render.RenderConfig(),
                    camera_file: Path | None = None, azimuth: float | None = None,
                    elevation: float | None = None, distance: float | None = None,
                    size: tuple[int, int] | None = None, fps: float | None = None,
                    loops: int = 1) -> dict:
    """Render ``clip`` into the sequence folder ``out``.

    Every input is checked before anything is written. Returns a summary: frames,
    width, height, fps, seconds (rendering and encoding the frames), render_fps,
    visible (fraction of visible markers), warnings, out.
    """
    out = Path(out)
    motion = load_motion(clip, fps, loops)
    if camera_file is None:
        azimuth, elevation, distance = (CAMERA_DEFAULTS[k] if v is None else v for k, v in
                                        (("azimuth", azimuth), ("elevation", elevation),
                                         ("distance", distance)))
    camera = choose_camera(motion.Y, camera_file, azimuth, elevation, distance, size)
    warnings = check_framing(motion.Y, camera, str(camera_file) if camera_file else
                             "--azimuth/--elevation/--distance")
    check_out_folder(out)
    target = out.resolve()
    if not target.name:
        raise InputError(f"--out: {out} cannot be a sequence folder")
    for w in warnings:
        say(w)
    truth = render.ground_truth(motion.Y, camera)
    renderer = render.SequenceRenderer(motion.Y, camera, motion.fps, config)
    cfg = {"clip": motion.name, "fps": motion.fps, "loops": loops,
           "camera": str(camera_file) if camera_file else
           {"azimuth": azimuth, "elevation": elevation, "distance": distance},
           "render": config.to_dict()}
    inputs = [motion.source] + ([camera_file] if camera_file else [])
    with staged_folder(target) as tmp:
        seconds = write_frames(tmp / "video.avi", renderer, camera, motion.fps,
                               config.jpeg_quality)
        check_video(tmp / "video.avi", len(motion.Y), camera)
        plate = through_codec(renderer.background(), tmp / ".background.avi", camera,
                              motion.fps, config.jpeg_quality)
        if not cv2.imwrite(str(tmp / "background.png"), plate):
            raise MonoposeError(f"{out}: cannot write background.png")
        camera.save(tmp / "camera.json")
        write_truth(tmp / "truth.h5", truth, motion.fps, cfg, artifacts.file_hash(*inputs))
    return {"out": str(out), "frames": len(motion.Y), "width": camera.width,
            "height": camera.height, "fps": motion.fps, "seconds": seconds,
            "render_fps": len(motion.Y) / max(seconds, 1e-9),
            "visible": float(truth.visible.mean()), "warnings": warnings}


def write_overlay(folder: Path, frame: int, path: Path) -> Path:
    """Frame ``frame`` of a sequence folder's video with its ``markers2d`` drawn
    (green visible, red hidden) into the PNG ``path``: the whole frame, and beside it
    the person enlarged (the frame without drawings, then with them)."""
    import h5py
    folder = Path(folder)
    cap = cv2.VideoCapture(str(folder / "video.avi"))
    cap.set(cv2.CAP_PROP_POS_FRAMES, frame)
    ok, image = cap.read()
    cap.release()
    if not ok:
        raise InputError(f"{folder / 'video.avi'}: cannot read frame {frame}")
    with h5py.File(folder / "truth.h5", "r") as f:
        m2d, vis = f["markers2d"][frame], f["visible"][frame]
    drawn = render.draw_markers(image, m2d, vis)
    ok = np.all(np.isfinite(m2d), axis=1)
    parts = [drawn]
    if ok.any():
        lo = np.floor(m2d[ok].min(axis=0)).astype(int) - 40
        hi = np.ceil(m2d[ok].max(axis=0)).astype(int) + 40
        x0, y0 = np.maximum(lo, 0)
        x1, y1 = np.minimum(hi, [image.shape[1], image.shape[0]])
        if x1 > x0 and y1 > y0:
            zoom = image.shape[0] / (y1 - y0)
            big = [cv2.resize(im[y0:y1, x0:x1], None, fx=zoom, fy=zoom,
                              interpolation=cv2.INTER_NEAREST)[:image.shape[0]]
                   for im in (image, render.draw_markers(image, m2d, vis, radius=1))]
            parts += big
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.concatenate(parts, axis=1))
    return path


def render_speed(clip: str = "walker/turn_left1", loops: int = 4, repeats: int = 3,
                 size: tuple[int, int] = DEFAULT_SIZE) -> dict:
    """Frames per second of rendering at ``size``: the frames alone, and the frames
    plus MJPG encoding; the best of ``repeats`` runs (the machine may be shared)."""
    motion = load_motion(clip, None, loops)
    camera = choose_camera(motion.Y, None, *CAMERA_DEFAULTS.values(), size)
    t0 = time.perf_counter()
    renderer = render.SequenceRenderer(motion.Y, camera, motion.fps, render.RenderConfig())
    setup = time.perf_counter() - t0
    frames_only, encoded = [], []
    with tempfile.TemporaryDirectory() as d:
        for _ in range(repeats):
            t0 = time.perf_counter()
            for i in range(len(renderer)):
                renderer.render(i)
            frames_only.append(len(renderer) / (time.perf_counter() - t0))
            s = write_frames(Path(d) / "v.avi", renderer, camera, motion.fps, 95)
            encoded.append(len(renderer) / s)
    return {"frames": len(renderer), "width": size[0], "height": size[1],
            "setup_seconds": setup, "render_fps": max(frames_only),
            "render_and_encode_fps": max(encoded), "runs_render_fps": frames_only,
            "runs_render_and_encode_fps": encoded}


if __name__ == "__main__":  # python -m monopose_cli.render_job: the speed benchmark
    print(json.dumps(render_speed(), indent=1))
