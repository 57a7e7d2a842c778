"""``monopose show RUN/ --frame N``: one frame of a run at a glance.

A PNG of two panels: the video frame with the 2D beliefs of ``RUN/nbp2d.h5`` (100
samples per part, drawn by their weights as thin part axes) and the 3D pose of
``RUN/track.h5`` (else ``RUN/moe.h5``) projected with the run's camera as a stick
figure; beside it the same 3D pose in the world (metres, Y up, equal aspect, the
ground y = 0 and the direction to the camera).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from stages.body.camera import Camera
from stages.body.skeleton import MARKER_NAMES, N_PARTS
from stages.body.state2d import endpoints_from_states
from stages.errors import InputError

from . import artifacts
from .eval_job import (BONES, CENTRE_BGR, LEFT_BGR, RIGHT_BGR, crop_boxes, draw_skeleton,
                       put_label)
from .nbp2d_job import belief_samples, draw_axes
from .proposals_job import read_frames, read_run_inputs

#: The 3D estimates ``show`` draws, best first: (name, file, stage attribute).
POSE_SOURCES = (("track", "track.h5", "track"), ("moe", "moe.h5", "predict-moe"))
N_SAMPLES = 100


@dataclass
class FrameView:
    """What ``show`` draws of one frame.

    Attributes
    ----------
    image : ndarray of shape (H, W, 3), uint8
        The video frame (BGR).
    samples : ndarray of shape (10, n, 5) or None
        Samples of each part's 2D belief (None without nbp2d.h5).
    markers_mm : ndarray of shape (15, 3) or None
        The 3D pose, world millimetres (None without track.h5 and moe.h5).
    source : str or None
        ``"track"`` or ``"moe"``.
    """

    frame: int
    image: np.ndarray
    camera: Camera
    samples: np.ndarray | None
    markers_mm: np.ndarray | None
    source: str | None


def _frame_of(f, path: Path, name: str, n_frames: int, frame: int, tail: tuple) -> np.ndarray:
    if name not in f:
        raise InputError(f"{path}: no dataset '{name}'")
    d = f[name]
    if d.ndim != 1 + len(tail) or d.shape[0] != n_frames or \
            any(t is not None and s != t for s, t in zip(d.shape[1:], tail)):
        raise InputError(f"{path}: '{name}' has shape {d.shape}, expected "
                         f"({n_frames}, {', '.join('N' if t is None else str(t) for t in tail)})"
                         f" for the run's {n_frames} frames")
    return d[frame].astype(float)


def read_frame_view(run_dir: Path, frame: int, n_samples: int = N_SAMPLES) -> FrameView:
    """The frame, its belief samples and 3D pose; one-line errors for a frame outside the
    video, a run with nothing to show or artifacts of the wrong size."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputError(f"{run_dir}: not a run folder")
    video, camera, _, info = read_run_inputs(run_dir)
    T = info.n_frames
    if not 0 <= frame < T:
        raise InputError(f"--frame: {frame} is outside 0..{T - 1} ({video} has {T} frames)")
    samples = None
    path = run_dir / "nbp2d.h5"
    if path.is_file():
        with artifacts.open_artifact(path, "nbp2d") as f:
            st = _frame_of(f, path, "beliefs/states", T, frame, (N_PARTS, None, 5))
            w = _frame_of(f, path, "beliefs/weights", T, frame, (N_PARTS, st.shape[1]))
        samples = belief_samples(st, w, n_samples, frame)
    markers, source = None, None
    for name, fname, stage in POSE_SOURCES:
        path = run_dir / fname
        if path.is_file():
            with artifacts.open_artifact(path, stage) as f:
                markers = _frame_of(f, path, "markers3d", T, frame, (len(MARKER_NAMES), 3))
            source = name
            break
    if samples is None and markers is None:
        raise InputError(f"{run_dir}: nothing to show (no nbp2d.h5, track.h5 or moe.h5); "
                         f"run `monopose infer` first")
    image = read_frames(video, [frame])[0]
    return FrameView(frame, image, camera, samples, markers, source)


def _overlay(img: np.ndarray, view: FrameView, offset: np.ndarray, scale: float,
             thickness: int) -> None:
    """Draw the belief samples (1 px) and the projected 3D pose (``thickness``, outlined
    in black, white joints) on ``img``, an image of the frame cropped at ``offset``
    (x, y) and scaled by ``scale``; in place."""
    if view.samples is not None:
        st = view.samples.transpose(1, 0, 2).copy()                      # (n, 10, 5)
        st[..., :2] = (st[..., :2] - offset) * scale
        st[..., 3] *= scale                                              # px per metre
        draw_axes(img, st)
    if view.markers_mm is not None:
        px = (view.camera.project(view.markers_mm / 1000.0) - offset) * scale
        draw_skeleton(img, px, (0, 0, 0), thickness + 2)
        draw_skeleton(img, px, None, thickness)
        for p in px[np.all(np.isfinite(px), axis=1)]:
            cv2.circle(img, tuple(int(round(v)) for v in np.clip(p, -1e5, 1e5)),
                       thickness, (255, 255, 255), -1, cv2.LINE_AA)


def person_box(view: FrameView) -> np.ndarray:
    """x0, y0, x1, y1 of a 3:4 crop around the person: the projected 3D pose, else the
    belief samples' part axes."""
    H, W = view.image.shape[:2]
    if view.markers_mm is not None:
        pts = view.camera.project(view.markers_mm / 1000.0)
    else:
        pts = endpoints_from_states(view.samples.transpose(1, 0, 2)).reshape(-1, 2)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    pts = pts[(pts[:, 0] > -W) & (pts[:, 0] < 2 * W) & (pts[:, 1] > -H) & (pts[:, 1] < 2 * H)]
    if len(pts) == 0:
        return np.array([0, 0, W, H])
    return crop_boxes(pts[None], W, H, margin=0.45)[0]    # the head is above its marker


def draw_image_panels(view: FrameView) -> tuple[np.ndarray, np.ndarray]:
    """The whole frame with the overlay (and the zoomed region outlined), and the zoom:
    the crop around the person scaled to the frame's height, drawn at that scale
    (belief samples thin, the projected 3D pose thick; left limbs blue, right orange)."""
    H = view.image.shape[0]
    x0, y0, x1, y1 = (int(v) for v in person_box(view))
    scale = H / (y1 - y0)
    zoom = cv2.resize(view.image[y0:y1, x0:x1], (max(1, round((x1 - x0) * scale)), H),
                      interpolation=cv2.INTER_CUBIC)
    _overlay(zoom, view, np.array([x0, y0], float), scale, 3)
    full = view.image.copy()
    _overlay(full, view, np.zeros(2), 1.0, 1)
    cv2.rectangle(full, (x0, y0), (x1 - 1, y1 - 1), (255, 255, 255), 1, cv2.LINE_AA)
    what = []
    if view.samples is not None:
        what.append(f"2D beliefs (nbp2d, {view.samples.shape[1]} samples/part)")
    if view.markers_mm is not None:
        what.append(f"3D {view.source} projected")
    put_label(full, f"frame {view.frame}: " + " + ".join(what))
    put_label(zoom, "zoom")
    return full, zoom


def _rgb(bgr: tuple) -> tuple:
    return tuple(c / 255.0 for c in bgr[::-1])


def draw_3d_panel(view: FrameView, size: tuple[int, int]) -> np.ndarray:
    """The 3D pose in the world as a BGR image of ``size`` (width, height): metres, world
    Y up, equal aspect, the ground y = 0 and a dashed line towards the camera.

    matplotlib's axes (X, Y, Z) show world (z, x, y): a rotation (a cyclic permutation),
    so the view is not mirrored and Z, matplotlib's vertical, is the world's up."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    w, h = size
    fig = Figure(figsize=(w / 100, h / 100), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection="3d")
    fig.subplots_adjust(0, 0, 1, 0.93)
    if view.markers_mm is None or not np.isfinite(view.markers_mm).all(axis=1).any():
        ax.set_axis_off()
        ax.text2D(0.5, 0.5, "no 3D pose" + ("" if view.source else "\n(no track.h5 or moe.h5)"),
                  ha="center", transform=ax.transAxes)
    else:
        m = view.markers_mm / 1000.0
        M = lambda p: (p[..., 2], p[..., 0], p[..., 1])          # world -> matplotlib
        ok = np.all(np.isfinite(m), axis=1)
        lo = np.minimum(m[ok].min(0), [np.inf, 0.0, np.inf])     # keep the ground in view
        hi = np.maximum(m[ok].max(0), [-np.inf, 0.0, -np.inf])
        centre, half = (lo + hi) / 2, max(0.6, 0.6 * float((hi - lo).max()))
        # the ground y = 0: a grid of 0.25 m under the person
        cx, cz = centre[0], centre[2]
        for v in np.arange(-half, half + 1e-9, 0.25):
            for a, b in (((cx + v, 0, cz - half), (cx + v, 0, cz + half)),
                         ((cx - half, 0, cz + v), (cx + half, 0, cz + v))):
                ax.plot(*M(np.array([a, b])), color="0.85", lw=0.6)
        # towards the camera, on the ground
        pelvis = m[MARKER_NAMES.index("pelvis")]
        d = view.camera.centre - pelvis
        d[1] = 0.0
        if np.linalg.norm(d) > 1e-9 and np.all(np.isfinite(pelvis)):
            d = d / np.linalg.norm(d) * 0.9 * half
            line = np.array([[pelvis[0], 0, pelvis[2]], [pelvis[0] + d[0], 0, pelvis[2] + d[2]]])
            ax.plot(*M(line), color="0.4", lw=1.2, ls="--")
            ax.text(*M(line[1]), "camera", color="0.3", fontsize=8)
        for a, b in BONES:
            if ok[a] and ok[b]:
                name = MARKER_NAMES[b]
                c = LEFT_BGR if name.startswith("left") else RIGHT_BGR \
                    if name.startswith("right") else CENTRE_BGR
                ax.plot(*M(m[[a, b]]), color=_rgb(c) if c != CENTRE_BGR else (0.75, 0.6, 0.0),
                        lw=2.5, solid_capstyle="round")
        ax.scatter(*M(m[ok]), color="k", s=8, depthshade=False)
        ax.set_xlim(centre[2] - half, centre[2] + half)
        ax.set_ylim(centre[0] - half, centre[0] + half)
        ax.set_zlim(centre[1] - half, centre[1] + half)
        ax.set_box_aspect((1, 1, 1))
        ax.set_xlabel("z (m)", fontsize=8, labelpad=-4)
        ax.set_ylabel("x (m)", fontsize=8, labelpad=-4)
        ax.set_zlabel("y, up (m)", fontsize=8, labelpad=-4)
        ax.tick_params(labelsize=6, pad=-2)
        # seen from 50 degrees round from the camera, a little from above
        cam = view.camera.centre - pelvis
        azim = np.degrees(np.arctan2(cam[0], cam[2])) if np.all(np.isfinite(cam)) else 0.0
        ax.view_init(elev=15, azim=azim + 50)
    fig.suptitle(f"frame {view.frame}: 3D {view.source} (world, metres)" if view.source
                 else f"frame {view.frame}", fontsize=10)
    fig.canvas.draw()
    rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3]
    return np.ascontiguousarray(rgb[..., ::-1])


def show_figure(view: FrameView) -> np.ndarray:
    """The three panels side by side (BGR): frame, zoom, 3D."""
    full, zoom = draw_image_panels(view)
    h = full.shape[0]
    right = draw_3d_panel(view, (h, h))
    if right.shape[0] != h:
        right = cv2.resize(right, (round(right.shape[1] * h / right.shape[0]), h))
    return np.hstack([full, zoom, right])


def default_out(run_dir: Path, frame: int) -> Path:
    return Path(run_dir) / "figures" / f"show_{frame:05d}.png"


def write_png(path: Path, img: np.ndarray) -> Path:
    """``img`` as a PNG at ``path``, through a temporary file renamed into place."""
    path = Path(path)
    ok, data = cv2.imencode(".png", img)
    if not ok:
        raise InputError(f"{path}: cannot encode the image")
    try:
        with artifacts.atomic_path(path) as tmp:
            tmp.write_bytes(data.tobytes())
    except OSError as exc:
        raise InputError(f"--out: cannot write {path} ({exc.strerror or exc})") from None
    return path


def show_frame(run_dir: Path, frame: int, out: Path | None = None) -> dict:
    """Write the ``show`` PNG of one frame of a run; returns where and what it drew."""
    view = read_frame_view(run_dir, frame)
    path = write_png(out or default_out(run_dir, frame), show_figure(view))
    return {"out": str(path), "frame": frame, "beliefs": view.samples is not None,
            "pose": view.source}
