"""``monopose track RUN/``: the 3D tracker of §6 over the whole video, into
``RUN/track.h5``.

The per-frame image features (silhouette and edge distance maps) are computed in
parallel, then the runs of the chain smoother over the batch (one per worker), then
the fit of every run's poses to their frames, their combination, the depth mirrors'
fit and the combination again under the heading prior; with ``track.fit_width`` the
person's width is measured at that track (stages.body_width) and, when it is more
than ``track.width_tolerance`` off the radii used, all of this runs again with the
body's radii scaled to it, until the width measured moves less than
``track.width_settle`` (at most ``track.width_passes`` measurements); then
``track.rounds`` rounds of
the combined track's limbs re-seated on the images (stages.limbs3d) and its smoothing
over time (with ``track.refit_root_m`` > 0, one more fit to the images between two
smoothings). The artifact is
written atomically and reused when its config and inputs are unchanged; a killed run
leaves no ``track.h5`` and simply runs again.
"""
from __future__ import annotations

import dataclasses
import json
import sys
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import h5py
import numpy as np

from stages import (body_width, chamfer, fit2d, limbs3d, part_likelihood, person_region,
                    track3d)
from stages.body.skeleton import MARKER_NAMES, forward_kinematics
from stages.body.state2d import endpoints_from_states
from stages.errors import InputError
from stages.features import canny_edges, foreground_probability

from . import artifacts, proposals_job
from .proposals_job import check_frame_count, read_frames, read_run_inputs
from .runner import chunks_of, frame_rng, map_tasks, task_groups, up_to_date

OUT_NAME = "track.h5"
STAGE = "track"
DEFAULT_FPS = 30.0


@dataclass
class FeatureTask:
    """Chamfer distance maps of a chunk of frames (runs in a worker)."""

    video: Path
    background: np.ndarray
    config: chamfer.ChamferConfig
    seed: int
    axes: np.ndarray | None = None     # (T, 10, 2, 2) the 2D stage's part axes (px): with
                                       # chamfer.person_margin > 0 the foreground is cut
                                       # to that person (stages.person_region)
    masks: Path | None = None          # proposals.h5 with the frames' foreground masks
                                       # at chamfer.fg_threshold
                                       # (proposals_job.foreground_masks)

    def __call__(self, frames: list[int]) -> list[chamfer.ChamferFeatures]:
        out = []
        cut = self.axes is not None and self.config.person_margin > 0
        heights = person_region.person_heights(self.axes) if cut else None
        masks = (proposals_job.read_masks(self.masks, frames) if self.masks is not None
                 else None)
        for k, (t, img) in enumerate(zip(frames, read_frames(self.video, frames))):
            # the Chamfer maps need the foreground and the edges only (not the part
            # likelihoods' log ratio and its integral image, stages.features.Features);
            # the foreground as the proposals stage found it, when it kept the masks
            fg = foreground_probability(img, self.background) if masks is None else masks[k]
            edges = canny_edges(img)
            region = None
            if cut:
                near = person_region.neighbour_frames(t, len(self.axes), REGION_FRAMES)
                region = person_region.body_regions(img.shape[:2], self.axes[near],
                                                    heights[t], self.config.person_margin)
            out.append(chamfer.chamfer_features(fg, edges, self.config,
                                                frame_rng(self.seed, t), region))
        return out


#: The person's 2D region of a frame is drawn from the 2D poses of this many frames
#: before and after it too (one frame's misplaced limb does not cut the person).
REGION_FRAMES = 2


def frame_features(video: Path, background: np.ndarray, n_frames: int,
                   config: chamfer.ChamferConfig, seed: int, jobs: int,
                   progress: bool, axes: np.ndarray | None = None,
                   masks: Path | None = None) -> list[chamfer.ChamferFeatures]:
    """:class:`stages.chamfer.ChamferFeatures` of every frame, in parallel chunks
    (``axes``: the 2D stage's part axes (T, 10, 2, 2), ``masks``: the proposals' file
    of foreground masks, see :class:`FeatureTask`)."""
    chunks = chunks_of(range(n_frames), 8)     # small enough to share out evenly
    results = map_tasks(FeatureTask(video, background, config, seed, axes, masks),
                        [(c,) for c in chunks], jobs, progress, "track: features",
                        [len(c) for c in chunks])
    return [f for res in results for f in res]


@dataclass
class RefineTask:
    """Fit the candidate poses of a chunk of frames to their frames (runs in a worker)."""

    camera: object
    chamfer_config: chamfer.ChamferConfig
    config: track3d.TrackConfig
    stance: track3d.Stance | None = None
    n_iter: int | None = None        # LM iterations (None: config.refine_iter)
    root_m: float | None = None      # root prior std, m (None: config.refine_root_m)

    def __call__(self, poses: np.ndarray, feats: list) -> np.ndarray:
        """poses (n, K, 47) of n frames -> (n, K, 47); the n K candidates are fitted
        together (independent problems in one batch, :func:`stages.fit2d.refine_frames`)."""
        prior = None if self.stance is None else partial(track3d.stance_residuals,
                                                         stance=self.stance)
        root_m = self.config.refine_root_m if self.root_m is None else self.root_m
        n_iter = self.config.refine_iter if self.n_iter is None else self.n_iter
        sigmas = fit2d.prior_sigmas(root_m)
        return fit2d.refine_frames(poses, self.camera, list(feats), self.chamfer_config,
                                   self.config.refine_sigma_px, n_iter, sigmas,
                                   prior_residuals=prior)


def map_frames(task, poses: np.ndarray, feats: list, person: np.ndarray, label: str,
               jobs: int, progress: bool, frames_per_task: int = 4) -> np.ndarray:
    """``task(poses (n, ...), feats (n,)) -> poses`` over the frames with a person, in
    parallel chunks of ``frames_per_task`` frames; frames without one keep their poses
    (T, ...)."""
    out = np.array(poses, float)
    frames = np.flatnonzero(person)
    if len(frames) == 0:
        return out
    chunks = chunks_of(frames.tolist(), frames_per_task)
    results = map_tasks(task, [(poses[c], [feats[t] for t in c]) for c in chunks], jobs,
                        progress, label, [len(c) for c in chunks])
    out[frames] = track3d.normalise_pose(np.concatenate(list(results)))
    return out


def refine_poses(poses: np.ndarray, camera, feats: list, person: np.ndarray, chamfer_config,
                 config, jobs: int, progress: bool, stance: track3d.Stance | None = None,
                 n_iter: int | None = None, root_m: float | None = None) -> np.ndarray:
    """Each frame's candidate poses (T, K, 47) fitted to its silhouette and edges, with
    the starting pose as the prior mean (:func:`stages.fit2d.refine_to_image`), and the
    :func:`stages.track3d.stance_residuals` as a prior when ``stance`` is given. Frames
    without a person (``person`` (T,) False) keep their starting poses.

    A task fits 4 to 8 frames' candidates in one least-squares batch (about 32 poses:
    at 640 x 480, one candidate per frame took 15.8 ms a frame fitted alone, 7.0 in
    batches of 8 frames; 9 candidates per frame gain nothing beyond 4 frames)."""
    frames_per_task = int(np.clip(32 // max(poses.shape[1], 1), 4, 8))
    return map_frames(RefineTask(camera, chamfer_config, config, stance, n_iter, root_m),
                      poses, feats, person, "track: refine", jobs, progress, frames_per_task)


def frame_log_likelihood(Y: np.ndarray, camera, feats: chamfer.ChamferFeatures,
                         chamfer_config: chamfer.ChamferConfig,
                         stance: track3d.Stance | None, parts: tuple | None = None,
                         edges: bool = False):
    """log phi(I | Y) + the stance prior (n,) of poses Y (n, 47) against one frame;
    with ``parts``, of poses that differ from Y[0] only in those parts (a limb's
    configurations: :mod:`stages.part_likelihood` scores just them); with ``edges``
    (not with ``parts``), also D_edge (n,), the visible outline's mean distance to the
    image edges (px, :func:`stages.chamfer.edge_term`) from the same Chamfer pass."""
    pts = forward_kinematics(Y).points           # once, for both terms
    if parts is None:
        costs = chamfer.chamfer_costs(Y, camera, feats, chamfer_config, pts)
        ll = chamfer.costs_log_likelihood(costs, chamfer_config)
    else:
        ll = part_likelihood.changed_parts_log_likelihood(Y, parts, camera, feats,
                                                          chamfer_config, pts)
    if stance is not None:
        ll = ll + track3d.stance_log_prior(Y, stance, pts)
    return (ll, costs["edge"]) if edges else ll


@dataclass
class ReseatTask:
    """Re-seat the limbs of a chunk of frames' poses on their frames (runs in a worker)."""

    camera: object
    chamfer_config: chamfer.ChamferConfig
    library: dict
    sweeps: int
    stance: track3d.Stance | None = None

    def __call__(self, poses: np.ndarray, feats: list) -> np.ndarray:
        """poses (n, 47) of n frames -> (n, 47)."""
        def frame(f: chamfer.ChamferFeatures):
            """The frame's likelihood of a limb's candidates, as reseat_limbs calls it."""
            return lambda Y, parts: frame_log_likelihood(Y, self.camera, f,
                                                         self.chamfer_config, self.stance,
                                                         parts)

        return np.stack([limbs3d.reseat_limbs(Y, self.library, frame(f), self.sweeps)
                         for Y, f in zip(poses, feats)])


def reseat_poses(poses: np.ndarray, camera, feats: list, person: np.ndarray, library: dict,
                 chamfer_config, config, jobs: int, progress: bool,
                 stance: track3d.Stance | None) -> np.ndarray:
    """The tracked poses (T, 47) with each limb re-seated on its frame
    (:func:`stages.limbs3d.reseat_limbs`, ``config.reseat_sweeps`` sweeps); frames
    without a person keep theirs."""
    return map_frames(ReseatTask(camera, chamfer_config, library, config.reseat_sweeps,
                                 stance), poses, feats, person, "track: limbs", jobs, progress)


@dataclass
class FrameLikelihood:
    """log phi(I_t | Y) + the stance prior, frame by frame (picklable for the workers)."""

    camera: object
    feats: list
    chamfer_config: chamfer.ChamferConfig
    stance: track3d.Stance | None
    person: np.ndarray

    def __call__(self, t: int, Y: np.ndarray, edges: bool = False):
        """Frame t's log-likelihoods (n,) of poses Y (n, 47); with ``edges`` also their
        D_edge (n,) (:func:`frame_log_likelihood`)."""
        if not self.person[t]:   # no person in the image: the temporal model bridges it
            return (np.zeros(len(Y)), np.zeros(len(Y))) if edges else np.zeros(len(Y))
        return frame_log_likelihood(Y, self.camera, self.feats[t], self.chamfer_config,
                                    self.stance, edges=edges)

    def frames(self, Y: np.ndarray, edges: bool = False):
        """The log-likelihoods (T, K) of every frame's candidate poses Y (T, K, 47);
        with ``edges`` also their D_edge (T, K), 0 at frames without a person."""
        out = [self(t, Y[t], edges) for t in range(len(Y))]
        return tuple(np.stack(a) for a in zip(*out)) if edges else np.stack(out)


@dataclass
class SmoothTask:
    """One run of the particle smoother (runs in a worker)."""

    proposals: list
    temporal: track3d.TemporalGaussian
    loglik: FrameLikelihood
    config: track3d.TrackConfig

    def __call__(self, runs: list[int]) -> list[track3d.TrackResult]:
        """The runs numbered ``runs`` (each run's random draws are its number's)."""
        return [track3d.smoothing_run(k, self.proposals, self.temporal, self.loglik,
                                      self.config) for k in runs]


@dataclass(frozen=True)
class TrackScene:
    """What every pass of the tracker over one video shares: the camera, the frames'
    features and person mask (T,), the stance and heading priors, the frame rate and
    how the work runs."""

    camera: object
    feats: list
    person: np.ndarray
    stance: track3d.Stance | None
    heading: track3d.Heading | None
    fps: float
    jobs: int
    progress: bool
    labels: tuple | None = None      # labelled frames (frames (L,), markers2d (L, 15, 2))
    label_sigma_px: float = 10.0

    def likelihood(self, chamfer_config: chamfer.ChamferConfig) -> "FrameLikelihood":
        """The frames' log phi(I_t | Y) + stance prior with these Chamfer settings."""
        return FrameLikelihood(self.camera, self.feats, chamfer_config, self.stance,
                               self.person)

    def label_prior(self, poses: np.ndarray) -> np.ndarray:
        """:func:`stages.track3d.label_log_prior` of candidates (T, K, 47); 0 without
        labelled frames."""
        if self.labels is None:
            return np.zeros(poses.shape[:2])
        return track3d.label_log_prior(poses, self.camera, *self.labels, self.label_sigma_px)


def smoother_runs(scene: TrackScene, proposals: list, temporal, samples: np.ndarray,
                  expected: np.ndarray, config: track3d.TrackConfig,
                  chamfer_config: chamfer.ChamferConfig) -> list[track3d.TrackResult]:
    """The runs of the chain smoother (``config.restarts``, in one task per worker) and,
    with ``config.moe_candidate``, the MoE expected poses as one more candidate: the
    candidates (K) of :func:`combine_candidates`, not yet fitted."""
    sc = scene
    loglik = sc.likelihood(chamfer_config)
    n_runs = max(config.restarts, 1)
    # the runs in one task per worker: the task holds every frame's features (~20 MB
    # for 76 frames), which joblib pickles once a task
    groups = task_groups(n_runs, sc.jobs)
    runs = [r for res in map_tasks(SmoothTask(proposals, temporal, loglik, config),
                                   [(g,) for g in groups], sc.jobs, sc.progress,
                                   "track: smoothing", [len(g) * len(expected) for g in groups])
            for r in res]
    if config.moe_candidate:
        # a candidate that follows no lineage: when every run's particles have settled
        # on a wrong reading, the per-frame MoE expected pose, fitted, is still there
        # (its particle set: the frame's MoE samples, cycled to the runs' particle count)
        n = runs[0].particles.shape[1]
        particles = samples[:, np.arange(n) % samples.shape[1]]
        runs.append(track3d.TrackResult(pose=expected.astype(float), particles=particles,
                                        weights=np.full(particles.shape[:2], 1.0 / n)))
    return runs


def combine_candidates(scene: TrackScene, candidates: list, config: track3d.TrackConfig,
                       chamfer_config: chamfer.ChamferConfig
                       ) -> tuple[track3d.TrackResult, np.ndarray, np.ndarray]:
    """Every candidate (:func:`smoother_runs`, left unchanged) fitted to its frames,
    their combination, and with the heading prior the depth mirrors' fit and the
    combination again.

    Returns
    -------
    res : TrackResult
        The combined track.
    smoothed : ndarray of shape (T, K, 47)
        The K candidates before the fit.
    path : ndarray of shape (T,)
        The candidate each frame took (b K + k: reading b of candidate k,
        :func:`other_readings`).
    """
    sc = scene
    loglik = sc.likelihood(chamfer_config)
    runs = [dataclasses.replace(r) for r in candidates]     # their poses are replaced
    smoothed = np.stack([r.pose for r in runs], 1)                     # (T, K, 47)
    poses = smoothed
    if config.refine_iter > 0:
        poses = refine_poses(smoothed, sc.camera, sc.feats, sc.person, chamfer_config,
                             config, sc.jobs, sc.progress, sc.stance)
    ll, edge = loglik.frames(poses, edges=True)                        # (T, K) each
    for k, r in enumerate(runs):
        r.pose, r.log_likelihood = poses[:, k], ll[:, k]
    path = track3d.combine_runs(poses, ll + sc.label_prior(poses),
                                config.motion_m_per_s / sc.fps)
    if sc.heading is not None:
        runs, path = resolve_readings(sc, runs, path, loglik, chamfer_config, config, edge)
    return track3d.pick_path(runs, path), smoothed, path


def read_person(run_dir: Path, n_frames: int) -> np.ndarray:
    """nbp2d.h5's per-frame ``person`` mask (all True when absent)."""
    with h5py.File(Path(run_dir) / "nbp2d.h5", "r") as f:
        if "person" in f and len(f["person"]) == n_frames:
            return f["person"][()].astype(bool)
    return np.ones(n_frames, bool)


def read_axes2d(run_dir: Path, n_frames: int) -> np.ndarray | None:
    """The part axes (T, 10, 2, 2) px of nbp2d.h5's most likely 2D poses (None when
    it has none for every frame)."""
    with h5py.File(Path(run_dir) / "nbp2d.h5", "r") as f:
        if "map/X" not in f or len(f["map/X"]) != n_frames:
            return None
        X = f["map/X"][()].astype(float)
    return endpoints_from_states(X) if np.isfinite(X).all() else None


def read_labels2d(run_dir: Path) -> tuple[np.ndarray, np.ndarray] | None:
    """The labelled frames nbp2d was given (``labels/frames`` (L,), ``labels/markers2d``
    (L, 15, 2) px in nbp2d.h5), or None."""
    path = Path(run_dir) / "nbp2d.h5"
    if not path.exists():
        return None
    with h5py.File(path, "r") as f:
        if "labels/frames" not in f:
            return None
        return f["labels/frames"][()].astype(int), f["labels/markers2d"][()].astype(float)


def read_moe(run_dir: Path) -> tuple[np.ndarray, np.ndarray, str]:
    """The expected poses (T, 47), proposal samples (T, S, 47) and hash of RUN/moe.h5."""
    path = Path(run_dir) / "moe.h5"
    with artifacts.open_artifact(path, "predict-moe") as f:
        if not f["done"][()].all():
            raise InputError(f"{path}: not every frame is done")
        expected, samples = f["expected"][()], f["samples"][()].astype(float)
    return expected, samples, artifacts.file_hash(path)   # its content: a change re-tracks


def run_track(run_dir: Path, model_path: Path, config: track3d.TrackConfig,
              chamfer_config: chamfer.ChamferConfig = chamfer.ChamferConfig(),
              jobs: int = -1, force: bool = False, progress: bool = True) -> dict:
    """Track the run's video in 3D: ``RUN/track.h5`` with ``pose`` (T, 47), ``markers3d``
    (T, 15, 3) mm (world), ``samples`` (T, N, 47), ``weights`` (T, N)."""
    run_dir = Path(run_dir)
    video, camera, background, info = read_run_inputs(run_dir)
    expected, samples, moe_hash = read_moe(run_dir)
    check_frame_count(run_dir / "moe.h5", len(expected), info)
    rates = artifacts.load_temporal_rates(model_path)
    heading = read_heading(model_path) if config.heading else None
    library = artifacts.load_limb_library(model_path) if config.reseat_sweeps > 0 else None
    fps = info.fps or DEFAULT_FPS
    cfg = {"track": dataclasses.asdict(config), "chamfer": dataclasses.asdict(chamfer_config),
           "fps": fps}
    labels = read_labels2d(run_dir)
    inputs = moe_hash + artifacts.file_hash(model_path) + (
        "" if labels is None else "labels" + artifacts.array_digest(*labels))
    out = run_dir / OUT_NAME
    if not force and up_to_date(out, STAGE, cfg, inputs, len(expected)):
        return {"out": str(out), "frames": len(expected), "cached": True,
                **read_radius_scale(out), **fit_summary(read_image_px(out))}
    if out.exists() and not force:
        print(f"{out}: made with another config or inputs; recomputing", file=sys.stderr)
    feats = frame_features(video, background, info.n_frames, chamfer_config, config.seed,
                           jobs, progress, read_axes2d(run_dir, len(expected)),
                           proposals_job.foreground_masks(run_dir,
                                                          chamfer_config.fg_threshold))
    stance = None
    if config.ground_sigma_m > 0 or config.balance_m > 0:
        predictor, _ = artifacts.load_predictor(model_path)
        stance = track3d.Stance(predictor.ground_height, config.ground_sigma_m,
                                config.balance_m, config.ground_air_weight,
                                config.ground_air_sigma_m)

    person = read_person(run_dir, len(expected))
    proposals, temporal = track3d.chain_potentials(samples, expected, rates, fps, config)
    scene = TrackScene(camera, feats, person, stance, heading, fps, jobs, progress, labels,
                       config.label_sigma_px)
    candidates = smoother_runs(scene, proposals, temporal, samples, expected, config,
                               chamfer_config)
    res, smoothed, path = combine_candidates(scene, candidates, config, chamfer_config)
    person_feats = [f for f, p in zip(feats, person) if p]

    def measure() -> float:          # the person's width at the current track
        return body_width.estimate_radius_scale(res.pose[person], camera, person_feats,
                                                chamfer_config)[0]

    def track_with(radius_scale: float) -> None:    # the combination with those radii
        nonlocal chamfer_config, candidates, res, smoothed, path
        chamfer_config = dataclasses.replace(chamfer_config, radius_scale=radius_scale)
        if config.width_resmooth:
            candidates = smoother_runs(scene, proposals, temporal, samples, expected,
                                       config, chamfer_config)
        res, smoothed, path = combine_candidates(scene, candidates, config, chamfer_config)

    radius_scale, measured = settle_width(measure, track_with, chamfer_config.radius_scale,
                                          config)
    loglik = scene.likelihood(chamfer_config)
    for _ in range(config.rounds):        # alternate between the images and time
        if library is not None:
            res.pose = reseat_poses(res.pose, camera, feats, person, library,
                                    chamfer_config, config, jobs, progress, stance)
        if config.smooth_s > 0:
            res.pose = smooth_and_refit(res.pose, camera, feats, person, chamfer_config,
                                        config, fps, jobs, progress, stance)
    if library is not None or config.smooth_s > 0:
        res.log_likelihood = loglik.frames(res.pose[:, None])[:, 0]
    image_px = np.array([chamfer.mean_distance(res.pose[t][None], camera, feats[t],
                                               chamfer_config)[0] if person[t] else np.nan
                         for t in range(len(res.pose))])
    write_track(out, res, cfg, inputs, fps, chosen_smoothed(smoothed, path, camera, config),
                path, image_px, radius_scale, measured)
    return {"out": str(out), "frames": len(expected), "cached": False,
            **width_summary(radius_scale, measured), **fit_summary(image_px)}


def settle_width(measure: Callable[[], float], track_with: Callable[[float], None],
                 radius_scale: float, config: track3d.TrackConfig) -> tuple[float, float]:
    """The person's width by passes of measuring and tracking again (``track.fit_width``).

    The width is measured at the current track (``measure()``, stages.body_width);
    when it differs from the radii used by more than ``track.width_tolerance``, the
    track is made again with the body's radii times it (``track_with(scale)``). A track
    with too narrow radii comes too near, which makes the person measure a little
    narrower, so the measurement moves again: the passes go on until it moves less
    than ``track.width_settle``, at most ``track.width_passes`` measurements.

    Returns
    -------
    radius_scale : the radii's scale of the last track;  measured : the last
    measurement (NaN: none)
    """
    measured, tolerance = float("nan"), config.width_tolerance
    for _ in range(config.width_passes if config.fit_width else 0):
        measured = measure()
        if abs(measured / radius_scale - 1) <= tolerance:
            break
        radius_scale, tolerance = measured, config.width_settle
        track_with(radius_scale)
    return radius_scale, measured


#: A frame whose tracked pose is on average this far (px) from explaining its image
#: (chamfer.mean_distance) is poorly explained: well-tracked rendered walks give
#: 0.3-0.4 px (at most 3 px in a frame), tracks that lost the person 5 px and more.
POOR_FIT_PX = 2.0


def fit_summary(image_px: np.ndarray | None) -> dict:
    """``fit_median_px``, ``poor_frames`` (above POOR_FIT_PX) and ``fit_frames`` of the
    per-frame image fit (NaN: no person); empty for a track.h5 without it."""
    if image_px is None:
        return {}
    ok = np.isfinite(image_px)
    return {"fit_median_px": float(np.median(image_px[ok])) if ok.any() else float("nan"),
            "poor_frames": int(np.sum(image_px[ok] > POOR_FIT_PX)),
            "fit_frames": int(ok.sum())}


def read_radius_scale(path: Path) -> dict:
    """``radius_scale`` and ``measured_radius_scale`` of a track.h5 (empty for one
    written before they were recorded)."""
    with h5py.File(path, "r") as f:
        if "radius_scale" not in f.attrs:
            return {}
        return width_summary(float(f.attrs["radius_scale"]),
                             float(f.attrs.get("measured_radius_scale", np.nan)))


def width_summary(radius_scale: float, measured: float) -> dict:
    """``radius_scale`` (the radii's scale the track used) and, when the width was
    measured (finite), ``measured_radius_scale``."""
    out = {"radius_scale": radius_scale}
    if np.isfinite(measured):
        out["measured_radius_scale"] = measured
    return out


def read_image_px(path: Path) -> np.ndarray | None:
    """track.h5's per-frame ``image_px``, if it has one."""
    with h5py.File(path, "r") as f:
        return f["image_px"][()] if "image_px" in f else None


def fit_lines(r: dict) -> list[tuple[str, bool]]:
    """What to print of a track's image fit: (line, is_warning) pairs."""
    if "poor_frames" not in r:
        return []
    width = ""
    if "measured_radius_scale" in r:
        width = f"; body width measured {r['measured_radius_scale']:.2f} x the model's"
        width += (f" (tracked with {r['radius_scale']:.2f}: within tolerance)"
                  if r["radius_scale"] != r["measured_radius_scale"] else " (tracked with it)")
    elif "radius_scale" in r:
        width = f"; body width {r['radius_scale']:.2f} x the model's (as configured)"
    lines = [(f"image fit: median {r['fit_median_px']:.2f} px from explaining the frame; "
              f"{r['poor_frames']} of {r['fit_frames']} frames above {POOR_FIT_PX:g} px"
              f"{width}", False)]
    if r["poor_frames"] > 0.1 * max(r["fit_frames"], 1):
        lines.append((f"track: warning: {r['poor_frames']} of {r['fit_frames']} frames are "
                      f"poorly explained by the tracked pose: the 3D poses there are not to "
                      f"be trusted; check the foreground (clothes like the background, other "
                      f"moving people) and the camera file", True))
    return lines


def smooth_and_refit(pose: np.ndarray, camera, feats: list, person: np.ndarray,
                     chamfer_config, config, fps: float, jobs: int, progress: bool,
                     stance) -> np.ndarray:
    """The combined track (T, 47) smoothed over time (:func:`stages.track3d.smooth_track`),
    then, with ``config.refit_root_m`` > 0 and ``config.refine_iter`` > 0, fitted to its
    images once more near the smoothed poses (root prior std ``refit_root_m``,
    ``refine_iter`` iterations) and smoothed again: one round of alternating between
    the images and the temporal prior."""
    smoothed = track3d.smooth_track(pose, fps, config.smooth_s)
    if config.refit_root_m <= 0 or config.refine_iter <= 0:
        return smoothed
    refit = refine_poses(smoothed[:, None], camera, feats, person, chamfer_config, config,
                         jobs, progress, stance, root_m=config.refit_root_m)[:, 0]
    return track3d.smooth_track(refit, fps, config.smooth_s)


def read_heading(model_path: Path) -> track3d.Heading:
    """The model's :class:`stages.track3d.Heading`; refuses one learned on another
    velocity time scale."""
    speed, sigma, smooth_s = artifacts.load_heading(model_path)
    if not np.isclose(smooth_s, track3d.HEADING_SMOOTH_S):
        raise InputError(f"{model_path}: heading model made with a velocity time scale of "
                         f"{smooth_s} s (this version: {track3d.HEADING_SMOOTH_S} s); "
                         f"retrain it with `monopose train-moe`")
    return track3d.Heading(speed, sigma)


def other_readings(config: track3d.TrackConfig, camera) -> list:
    """The other readings of a candidate pose that the combination also weighs, each a
    function of poses (N, 47): the depth mirror (:func:`stages.track3d.depth_mirror`)
    and, with ``track.limb_exchanges``, the limb exchange
    (:func:`stages.track3d.limb_exchange`). A path index b K + k (b >= 1) is reading b
    of candidate k (K candidates)."""
    readings = [partial(track3d.depth_mirror, camera_centre=camera.centre)]
    if config.limb_exchanges:
        readings.append(track3d.limb_exchange)
    return readings


def resolve_readings(scene: TrackScene, runs: list, path: np.ndarray,
                     loglik: FrameLikelihood, chamfer_config, config, edge: np.ndarray
                     ) -> tuple[list, np.ndarray]:
    """The combination again, with the other readings of every candidate
    (:func:`other_readings`: its depth mirror, and its limb exchange) as more candidates
    and the scene's heading prior on all of them.

    A pose and its depth mirror (:func:`stages.track3d.depth_mirror`) explain the image
    alike, so a run may settle on either; they face opposite ways along the viewing
    ray, and the combined track's pelvis velocity, measured over ``HEADING_SMOOTH_S``,
    tells which one moves the way it faces (:class:`stages.track3d.Heading`). A pose
    and its limb exchange face the same way; the image (occlusion-aware edges) and
    continuity tell them apart, if anything does. Each new reading, nearly fitted
    already, gets ``config.mirror_refine_iter`` more iterations of the fit to its image
    (perspective, and the exchanged limbs' depths, make its image differ a little).
    The combination then maximises

        sum_t [log phi(I_t | Y_t) + log p(v_t | f(Y_t)) - w_e D_edge(Y_t)] - jump costs,

    D_edge the visible outline's mean distance to the image edges (px: ``edge`` (T, K)
    for the runs' poses, from the same pass as their log-likelihoods,
    :meth:`FrameLikelihood.frames`, and likewise for the new readings) and w_e
    ``config.reading_edge_weight``: a pose and its depth mirror draw their limbs in
    the opposite depth order, so where limbs overlap
    only the right reading's visible outline lies on the edges; log phi weighs that
    little against the silhouette, and where the heading prior errs (a turn's end, when
    the velocity measured over ``HEADING_SMOOTH_S`` lags the facing) it decides.

    The scene's labelled frames (:meth:`TrackScene.label_prior`) join that sum.

    Returns the runs (the other readings' K candidates appended, reading by reading)
    and the new path (T,).
    """
    sc = scene
    poses = np.stack([r.pose for r in runs], 1)                          # (T, K, 47)
    T, K = poses.shape[:2]
    new_runs, new_poses, new_edges = [], [], []
    for reading in other_readings(config, sc.camera):
        fitted = track3d.normalise_pose(reading(poses.reshape(T * K, -1))).reshape(T, K, -1)
        if config.mirror_refine_iter > 0 and config.refine_iter > 0:   # fitted as the others
            fitted = refine_poses(fitted, sc.camera, sc.feats, sc.person, chamfer_config,
                                  config, sc.jobs, sc.progress, sc.stance,
                                  config.mirror_refine_iter)
        fitted_ll, fitted_edge = loglik.frames(fitted, edges=True)       # (T, K) each
        for k, r in enumerate(runs):
            shape = r.particles.shape                                    # (T, N, 47)
            particles = reading(r.particles.reshape(-1, shape[-1])).reshape(shape)
            new_runs.append(track3d.TrackResult(pose=fitted[:, k], particles=particles,
                                                weights=r.weights,
                                                log_likelihood=fitted_ll[:, k]))
        new_poses.append(fitted)
        new_edges.append(fitted_edge)
    runs = runs + new_runs
    poses = np.concatenate([poses] + new_poses, 1)                       # (T, BK, 47)
    ll = np.stack([r.log_likelihood for r in runs], 1)
    ll = ll - config.reading_edge_weight * np.concatenate([edge] + new_edges, 1)
    prior = track3d.track_heading_prior(sc.heading, poses, poses[np.arange(T), path, :3],
                                        sc.camera.centre, sc.fps, config.heading_depth_noise)
    return runs, track3d.combine_runs(poses, ll + (prior + sc.label_prior(poses)),
                                      config.motion_m_per_s / sc.fps)


def chosen_smoothed(smoothed: np.ndarray, path: np.ndarray, camera,
                    config: track3d.TrackConfig) -> np.ndarray:
    """The chosen candidates' poses before the image fit (T, 47), from the candidates'
    ``smoothed`` (T, K, 47): a path index b K + k (b >= 1) is reading b of candidate k
    (:func:`other_readings`)."""
    K = smoothed.shape[1]
    chosen = smoothed[np.arange(len(path)), path % K]
    block = path // K
    for b, reading in enumerate(other_readings(config, camera), start=1):
        if np.any(block == b):
            chosen[block == b] = track3d.normalise_pose(reading(chosen[block == b]))
    return chosen


def write_track(out: Path, res: track3d.TrackResult, cfg: dict, inputs: str,
                fps: float, smoothed: np.ndarray, run: np.ndarray,
                image_px: np.ndarray, radius_scale: float = 1.0,
                measured_radius_scale: float = float("nan")) -> None:
    """The FORMATS.md tracking artifact, written atomically: ``pose`` and ``markers3d``
    are the reported poses (fitted, combined, smoothed and refitted), ``smoothed/pose``
    the chosen candidates before the image fit, ``smoothed/run`` which candidate each
    frame took: 0 … R - 1 the smoother runs (R = ``track.restarts``), R the MoE
    expected pose (``track.moe_candidate``),
    K + k the depth mirror of candidate k (``track.heading``; K candidates before),
    2 K + k its limb exchange (``track.limb_exchanges``);
    ``image_px`` each frame's image fit (:func:`stages.chamfer.mean_distance`);
    attributes ``radius_scale``: the body's radii times this in the reported poses' fit,
    ``measured_radius_scale``: the person's width measured in the video
    (``track.fit_width``, :mod:`stages.body_width`; used when it differs from
    ``chamfer.radius_scale`` by more than ``track.width_tolerance``, then until it
    moves less than ``track.width_settle``; NaN: not measured)."""
    markers = forward_kinematics(res.pose).markers * 1e3
    with artifacts.atomic_h5(out) as f:
        artifacts.stamp(f, STAGE, cfg, inputs)
        f.attrs["fps"] = fps
        f.attrs["radius_scale"] = float(radius_scale)
        f.attrs["measured_radius_scale"] = float(measured_radius_scale)
        f.create_dataset("pose", data=res.pose)
        d = f.create_dataset("markers3d", data=markers.astype(np.float32))
        d.attrs["names"] = json.dumps(list(MARKER_NAMES))
        d.attrs["units"] = "mm"
        f.create_dataset("samples", data=track3d.normalise_pose(res.particles)
                         .astype(np.float32))
        f.create_dataset("weights", data=res.weights.astype(np.float32))
        f.create_dataset("log_likelihood", data=res.log_likelihood)
        f.create_dataset("smoothed/pose", data=smoothed)
        f.create_dataset("smoothed/run", data=run.astype(np.int16))
        d = f.create_dataset("image_px", data=image_px.astype(np.float32))
        d.attrs["meaning"] = ("per frame: the reported pose's mean Chamfer distance to "
                              "explaining the image, px (chamfer.mean_distance); NaN: no "
                              "person")
        f.create_dataset("done", data=np.ones(len(res.pose), bool))
