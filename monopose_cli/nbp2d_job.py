"""``monopose nbp2d RUN/``: PAMPAS per frame (resumable, parallel), then the view
sequence by Viterbi, into ``RUN/nbp2d.h5``.

With ``nbp2d.colour_weight`` > 0 the 2D stage runs twice (§4.2's colour, learned from
the video itself): a silhouette-only first pass on ``nbp2d.colour_frames`` frames
gives each part's colour (``RUN/nbp2d_colour.h5``); the second pass proposes every
frame again with that colour term in the part likelihood and runs PAMPAS with it.
"""
from __future__ import annotations

import dataclasses
import json
import sys
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import cv2
import h5py
import numpy as np

from stages import nbp2d
from stages.body.camera import Camera
from stages.body.skeleton import MARKER_NAMES, N_PARTS
from stages.body.state2d import endpoints_from_states, markers2d_from_states
from stages.errors import InputError
from stages.features import compute_features
from stages.limbs2d import LimbModel
from stages.proposals import ColourModel, ProposalConfig, fit_colour_model, proposals_from_features

from . import artifacts
from .labels import Labels, read_labels
from .proposals_job import (check_frame_count, format_frames, person_mask, read_frames,
                            read_proposal_config, read_run_inputs)
from .runner import chunks_of, frame_rng, map_tasks, run_per_frame, up_to_date

FRAMES_NAME = "nbp2d_views.h5"
OUT_NAME = "nbp2d.h5"
COLOUR_NAME = "nbp2d_colour.h5"


@dataclass
class Nbp2dTask:
    """The per-frame work: features, then PAMPAS for the most promising views."""

    video: Path
    background: np.ndarray
    camera: Camera
    model: LimbModel
    config: nbp2d.Nbp2dConfig
    states: np.ndarray          # (T, 10, K, 5) proposals
    scores: np.ndarray          # (T, 10, K)
    colour: ColourModel | None = None          # the second pass's colour model
    proposal_config: ProposalConfig | None = None   # how proposals.h5 was made

    def __call__(self, frames: list[int]) -> dict[str, np.ndarray]:
        names = ("views", "scores", "states", "weights", "map", "posterior", "edge_px") + \
            (("joint",) if self.config.joint_samples else ()) + \
            (("proposals",) if self.colour is not None else ())
        out = {k: [] for k in names}
        for t, img in zip(frames, read_frames(self.video, frames)):
            feats = compute_features(img, self.background)
            if self.colour is None:
                states, scores = self.states[t].astype(float), self.scores[t].astype(float)
            else:                         # the second pass: proposals with colour too
                states, scores = proposals_from_features(feats, self.camera,
                                                         self.proposal_config, self.colour)
            r = nbp2d.infer_frame(feats, states, scores, self.model, self.config,
                                  frame_rng(self.config.seed, t), colour_model=self.colour)
            for k, v in (("views", r.views), ("scores", r.scores), ("states", r.states),
                         ("weights", r.weights), ("map", r.map_states),
                         ("posterior", r.view_posterior), ("joint", r.joint),
                         ("proposals", states), ("edge_px", r.edge_px)):
                if k in out:
                    out[k].append(v)
        return {k: np.stack(v) for k, v in out.items()}


def colour_frames(person: np.ndarray, n: int) -> list[int]:
    """Up to ``n`` frames with a person (``person`` (T,) bool), spread evenly over them."""
    frames = np.flatnonzero(person)
    if len(frames) == 0:
        return []
    idx = np.unique(np.linspace(0, len(frames) - 1, min(n, len(frames))).round().astype(int))
    return frames[idx].tolist()


def learn_colour(run_dir: Path, task: Nbp2dTask, person: np.ndarray, inputs: str,
                 jobs: int, progress: bool, force: bool = False,
                 labels: Labels | None = None) -> ColourModel | None:
    """The per-part colour model of §4.2, learned from the video itself: a silhouette-only
    first pass of the 2D stage (``task``, without colour) on ``colour_frames`` frames,
    then a Lab Gaussian per part from the foreground pixels under that pass's most
    likely configurations (:func:`stages.proposals.fit_colour_model`; a part seen on too
    few pixels keeps the whole person's Gaussian); with ``labels``, under the labelled
    frames' parts instead (:func:`stages.nbp2d.labelled_states`, no first pass). Cached
    in ``RUN/nbp2d_colour.h5`` (atomic; the first pass is deterministic, so a rerun
    after a kill learns the same model; ``force`` recomputes it). None when no frame
    shows a person."""
    key = task.config.per_frame_settings()
    path = Path(run_dir) / COLOUR_NAME
    if not force and up_to_date(path, "nbp2d-colour", key, inputs):
        with h5py.File(path, "r") as f:
            return read_colour(f) if "means" in f else None
    if labels is not None:
        frames = labels.frames.tolist()
        maps = list(nbp2d.labelled_states(labels.markers2d, task.camera))
    else:
        frames = colour_frames(person, task.config.colour_frames)
        maps = [r["map"][0, 0] for r in map_tasks(task, [([t],) for t in frames], jobs,
                                                   progress, "nbp2d: colour pass")]
    model = None
    if frames:
        feats = [compute_features(img, task.background)
                 for img in read_frames(task.video, frames)]
        model = fit_colour_model([f.lab for f in feats], [f.fg for f in feats],
                                 [X[:, None] for X in maps],
                                 weight=task.config.colour_weight)
    with artifacts.atomic_h5(path) as f:
        artifacts.stamp(f, "nbp2d-colour", key, inputs)
        if model is not None:
            write_colour(f, model)
        f.attrs["source"] = "labelled frames" if labels is not None else \
            "a silhouette-only first pass"
        f.create_dataset("frames", data=np.array(frames, int))
        f.create_dataset("labelled_states" if labels is not None else "first_pass_map",
                         data=np.array(maps, np.float32).reshape(-1, N_PARTS, 5))
        f.create_dataset("done", data=np.ones(len(person), bool))   # one model, every frame
    return model


COLOUR_FIELDS = ("means", "covs", "fg_mean", "fg_cov")


def write_colour(group: h5py.Group, model: ColourModel) -> None:
    """A ColourModel's Gaussians and weight into an HDF5 group."""
    for name in COLOUR_FIELDS:
        group.create_dataset(name, data=getattr(model, name))
    group.attrs["space"] = "CIE Lab (OpenCV float: L 0-100)"
    group.attrs["weight"] = model.weight


def read_colour(group: h5py.Group) -> ColourModel:
    """The ColourModel of :func:`write_colour`."""
    return ColourModel(*(group[name][()] for name in COLOUR_FIELDS),
                       weight=float(group.attrs["weight"]))


def read_proposals(run_dir: Path) -> tuple[np.ndarray, np.ndarray, str]:
    path = Path(run_dir) / "proposals.h5"
    with artifacts.open_artifact(path, "proposals") as f:
        states, scores = f["states"][()], f["scores"][()]
    return states, scores, artifacts.file_hash(path)   # its content: any change re-runs nbp2d


def run_nbp2d(run_dir: Path, model_path: Path, config: nbp2d.Nbp2dConfig, jobs: int = -1,
              force: bool = False, progress: bool = True,
              figures: list[int] | None = None, labels_path: Path | None = None) -> dict:
    """PAMPAS on every frame of a run, then the most probable view sequence; with
    ``labels_path`` (:mod:`monopose_cli.labels`), the colour model from the labelled
    frames and the view sequence held to their left and right."""
    run_dir = Path(run_dir)
    video, camera, background, info = read_run_inputs(run_dir)
    states, scores, prop_hash = read_proposals(run_dir)
    check_frame_count(run_dir / "proposals.h5", len(states), info)
    check_figure_frames(figures or [], len(states))
    labels = read_labels(labels_path, info.n_frames) if labels_path is not None else None
    model, model_cfg = artifacts.load_limb_model(model_path)
    k, n = 2 * config.views, config.n_particles     # each view and its mirror
    cfg = {"nbp2d": dataclasses.asdict(config), "model_action": model_cfg.get("action")}
    # the per-frame results stay valid when only the view sequence's settings change
    frames_cfg = {**cfg, "nbp2d": config.per_frame_settings()}
    inputs = prop_hash + artifacts.file_hash(model_path) + \
        ("" if labels is None else "labels" + labels.digest)
    task = Nbp2dTask(video, background, camera, model, config, states, scores)
    out = run_dir / OUT_NAME
    if not force and up_to_date(out, "nbp2d", cfg, inputs, info.n_frames) and \
            up_to_date(run_dir / FRAMES_NAME, "nbp2d-views", frames_cfg, inputs, info.n_frames):
        with h5py.File(out, "r") as f:
            chosen = {"states": f["beliefs/states"][()], "weights": f["beliefs/weights"][()],
                      "map": f["map/X"][()]}
            if figures and "proposals/states" in f:   # the second pass's own (colour)
                states = f["proposals/states"][()]
            exchanged = f["map/exchanged"][()] if "map/exchanged" in f else None
        written = [str(p) for p in write_figures(run_dir, video, states, chosen, figures or [])]
        return {"out": str(out), "frames": info.n_frames, "figures": written, "cached": True,
                **exchange_counts(exchanged)}
    person = person_mask(run_dir / "proposals.h5")
    colour = None
    if config.colour_weight > 0:
        colour = learn_colour(run_dir, task, person, inputs, jobs, progress, force, labels)
        task = dataclasses.replace(task, colour=colour,
                                   proposal_config=read_proposal_config(run_dir / "proposals.h5"))
    n_keep = states.shape[2]
    # chunks of 2 frames: the per-frame work is uneven, so small chunks balance the workers
    frames_path = run_per_frame(
        run_dir / FRAMES_NAME, "nbp2d-views", frames_cfg, inputs, info.n_frames, task,
        {"views": ((k,), np.int16), "scores": ((k,), np.float64),
         "states": ((k, N_PARTS, n, 5), np.float32), "weights": ((k, N_PARTS, n), np.float32),
         "map": ((k, N_PARTS, 5), np.float32), "posterior": ((nbp2d.N_VIEWS,), np.float32),
         "edge_px": ((k,), np.float64),
         **({"joint": ((k, config.joint_samples, N_PARTS, 5), np.float32)}
            if config.joint_samples else {}),
         **({"proposals": ((N_PARTS, n_keep, 5), np.float32)} if colour is not None else {})},
        jobs=jobs, chunk=2, progress=progress, force=force)
    with h5py.File(frames_path, "r") as f:
        views, vscores = f["views"][()].astype(int), f["scores"][()]
        maps = f["map"][()].astype(float)
        # the facing-follows-motion prior: the feet's ground track, from the best
        # candidate's ankles (their midpoint, the same for a pose and its mirror)
        ground = nbp2d.ground_points(markers2d_from_states(maps[:, 0]), camera)
        ground[~person] = np.nan                                  # no person: unknown
        heading = nbp2d.heading_log_prior(views, ground, camera.centre, info.fps,
                                          config.heading_speed, config.heading_sigma)
        edge_px = f["edge_px"][()]
        heading = heading - config.edge_weight * edge_px   # the occlusion edges
        if labels is not None:      # the labelled frames' reading, left and right
            heading = heading + nbp2d.label_log_prior(markers2d_from_states(maps),
                                                      labels.frames, labels.markers2d,
                                                      config.label_sigma_px)
        path = nbp2d.choose_views(views, vscores + heading, config.view_switch_cost, maps,
                                  config.motion_px)
        T = len(path)
        pick = lambda name: f[name][()][np.arange(T), path]
        chosen = {"states": pick("states"), "weights": pick("weights"), "map": pick("map"),
                  "edge_px": edge_px[np.arange(T), path]}
        if config.joint_samples:
            chosen["joint"] = pick("joint")
        posterior = f["posterior"][()]
        if "proposals" in f:
            states = f["proposals"][()]
    edge_gain = None
    if config.limb_identity and config.identity_edge_weight > 0:
        edge_gain = identity_edge_gain(video, background, model, chosen["map"],
                                       views[np.arange(len(path)), path], person, config,
                                       jobs, progress)
    exchanges = keep_limb_identity(chosen, person, config, labels, edge_gain)
    exchanged = None if exchanges is None else \
        np.stack([exchanges[p] for p in nbp2d.LIMB_PAIRS], 1)          # (T, 2)
    X = chosen["map"].astype(float)
    markers = markers2d_from_states(X)
    with artifacts.atomic_h5(out) as f:
        artifacts.stamp(f, "nbp2d", cfg, inputs)
        f.create_dataset("beliefs/states", data=chosen["states"])
        f.create_dataset("beliefs/weights", data=chosen["weights"])
        if "joint" in chosen:
            d = f.create_dataset("beliefs/joint", data=chosen["joint"])   # (T, S, 10, 5)
            d.attrs["about"] = "whole 2D poses drawn from the tree distribution over " \
                               "the belief particles and proposals (nbp2d.joint_samples)"
        f.create_dataset("view_posterior", data=posterior)
        d = f.create_dataset("view", data=views[np.arange(T), path].astype(np.int16))
        d.attrs["about"] = ("the chosen reading's view; where map/exchanged is set, its "
                            "depth order is that of the parts before the exchange")
        f.create_dataset("map/X", data=X.astype(np.float32))
        d = f.create_dataset("map/markers2d", data=markers.astype(np.float32))
        d.attrs["names"] = json.dumps(list(MARKER_NAMES))
        d.attrs["units"] = "px"
        d = f.create_dataset("map/edge_px", data=chosen["edge_px"].astype(np.float32))
        d.attrs["about"] = ("the visible outline's mean distance to image edges (px, "
                            "nbp2d.occlusion_edge_px; the view sequence's edge term)")
        f.create_dataset("person", data=person)
        if exchanged is not None:
            d = f.create_dataset("map/exchanged", data=exchanged)
            d.attrs["names"] = json.dumps(list(nbp2d.LIMB_PAIRS))
            d.attrs["about"] = ("the frames whose arms / legs were read the other way round "
                                "to keep each limb's identity (nbp2d.limb_identity); "
                                "map/edge_px is the reading's before that")
        if labels is not None:    # for the tracker (track_job.read_labels2d)
            f.create_dataset("labels/frames", data=labels.frames)
            d = f.create_dataset("labels/markers2d", data=labels.markers2d)
            d.attrs["about"] = "the labelled frames of --labels (px; NaN: not given)"
        if colour is not None:
            d = f.create_dataset("proposals/states", data=states.astype(np.float32))
            d.attrs["about"] = ("the second pass's proposals (10 x 100 per frame): with the "
                                "colour model of colour/, learned from a silhouette-only "
                                "first pass (nbp2d_colour.h5)")
            write_colour(f.create_group("colour"), colour)
        f.create_dataset("done", data=np.ones(T, bool))
    if not person.all():
        print(f"{out}: no person found in {int((~person).sum())} of {T} frames: "
              f"{format_frames(np.flatnonzero(~person).tolist())} (their poses are "
              f"guesses; `person` in nbp2d.h5 marks them)", file=sys.stderr)
    written = [str(p) for p in write_figures(run_dir, video, states, chosen, figures or [])]
    return {"out": str(out), "frames": T, "figures": written, "cached": False,
            **exchange_counts(exchanged)}


@dataclass
class IdentityEdgeTask:
    """:func:`stages.nbp2d.exchange_edge_gain` of a chunk of frames' chosen readings
    (runs in a worker)."""

    video: Path
    background: np.ndarray
    model: LimbModel
    band_px: int
    weight: float

    def __call__(self, frames: list[int], X: np.ndarray, views: np.ndarray) -> np.ndarray:
        """(n, 2) gains, in the order of ``nbp2d.LIMB_PAIRS``, of frames (n,) with
        readings X (n, 10, 5) in views (n,)."""
        out = []
        for img, x, v in zip(read_frames(self.video, frames), X, views):
            distance = nbp2d.edge_distance_map(compute_features(img, self.background),
                                               self.band_px)
            gain = nbp2d.exchange_edge_gain(distance, self.model, int(v), x, self.weight)
            out.append([gain[p] for p in nbp2d.LIMB_PAIRS])
        return np.array(out, float).reshape(len(frames), len(nbp2d.LIMB_PAIRS))


def identity_edge_gain(video: Path, background, model: LimbModel, X: np.ndarray,
                       views: np.ndarray, person: np.ndarray, config: nbp2d.Nbp2dConfig,
                       jobs: int, progress: bool) -> dict[str, np.ndarray]:
    """The image edges' say (log units, per pair (T,)) in exchanging each frame's
    chosen reading X (T, 10, 5), in views (T,): every frame with a person read once
    more (its features and edge distances; ``nbp2d.edge_band_px``), 0 elsewhere."""
    gain = np.zeros((len(X), len(nbp2d.LIMB_PAIRS)))
    frames = np.flatnonzero(person)
    chunks = chunks_of(frames.tolist(), 8)
    task = IdentityEdgeTask(video, background, model, config.edge_band_px,
                            config.identity_edge_weight)
    results = map_tasks(task, [(c, X[c].astype(float), views[c]) for c in chunks], jobs,
                        progress, "nbp2d: limb identity", [len(c) for c in chunks])
    for c, g in zip(chunks, results):
        gain[c] = g
    return {p: gain[:, i] for i, p in enumerate(nbp2d.LIMB_PAIRS)}


def keep_limb_identity(chosen: dict, person: np.ndarray, config: nbp2d.Nbp2dConfig,
                       labels: Labels | None,
                       edge_gain: dict[str, np.ndarray] | None = None) -> dict | None:
    """The chosen readings (``chosen``'s map, states, weights and joint samples, changed
    in place) with the arms and the legs exchanged where :func:`stages.nbp2d.limb_exchanges`
    says so; a labelled frame takes the reading nearer its labels. The proposals (and
    the figures' proposal panel) keep the parts as proposed. Returns the exchanges
    (None with ``nbp2d.limb_identity`` off)."""
    if not config.limb_identity:
        return None
    label_prior = None
    if labels is not None:
        label_prior = partial(nbp2d.label_log_prior, frames=labels.frames,
                              labels=labels.markers2d, sigma_px=config.label_sigma_px)
    exchanges = nbp2d.limb_exchanges(markers2d_from_states(chosen["map"].astype(float)),
                                     person, config.identity_motion_px,
                                     config.identity_cost, label_prior, edge_gain)
    for name, axis in (("map", 1), ("states", 1), ("weights", 1), ("joint", 2)):
        if name in chosen:
            chosen[name] = nbp2d.apply_exchanges(chosen[name], exchanges, axis)
    return exchanges


def exchange_counts(exchanged: np.ndarray | None) -> dict:
    """``{"exchanged": {pair: frames}}`` of a ``map/exchanged`` (T, 2) array, or {}."""
    if exchanged is None:
        return {}
    return {"exchanged": {p: int(n) for p, n in zip(nbp2d.LIMB_PAIRS, exchanged.sum(0))}}


# ---------------------------------------------------------------------- figures
PART_COLOURS = [(60, 60, 230), (0, 200, 255), (230, 120, 40), (255, 200, 90), (40, 180, 40),
                (140, 230, 120), (200, 60, 200), (240, 150, 240), (30, 120, 220),
                (120, 180, 255)]


def belief_samples(states: np.ndarray, weights: np.ndarray, n: int, seed: int) -> np.ndarray:
    """``n`` samples (10, n, 5) of each part's belief: particles (10, N, 5) drawn by
    their weights (10, N) (uniformly when a part's weights are not usable)."""
    rng = np.random.default_rng(seed)
    out = []
    for p in range(N_PARTS):
        w = np.where(np.isfinite(weights[p]) & (weights[p] > 0), weights[p], 0.0)
        w = w / w.sum() if w.sum() > 0 else np.full(len(w), 1.0 / len(w))
        out.append(states[p, rng.choice(len(w), size=n, p=w)])
    return np.stack(out)


def draw_axes(img: np.ndarray, X: np.ndarray, thickness: int = 1) -> None:
    """Draw part axes of states X (..., 10, 5) in their part colours."""
    E = endpoints_from_states(X.reshape(-1, N_PARTS, 5))
    for e in E:
        for p in range(N_PARTS):
            a, b = e[p]
            if np.all(np.isfinite(e[p])):
                cv2.line(img, tuple(int(round(x)) for x in a), tuple(int(round(x)) for x in b),
                         PART_COLOURS[p], thickness, cv2.LINE_AA)


def check_figure_frames(frames: list[int], n_frames: int) -> None:
    """Refuse --figures frames outside the video (before any work is done)."""
    bad = [t for t in frames if not 0 <= t < n_frames]
    if bad:
        raise InputError(f"--figures: frame {bad[0]} is outside 0..{n_frames - 1}")


def write_figures(run_dir: Path, video: Path, proposals: np.ndarray, chosen: dict,
                  frames: list[int]) -> list[Path]:
    """Fig. 2 for chosen frames: proposals | 100 belief samples per part | MAP."""
    paths = []
    check_figure_frames(frames, len(proposals))
    if not frames:
        return paths
    for t, img in zip(frames, read_frames(video, frames)):
        panels = [img.copy(), img.copy(), img.copy()]
        draw_axes(panels[0], proposals[t][:, :10].transpose(1, 0, 2).astype(float))
        # as many samples of each part's belief as it has particles
        st, w = chosen["states"][t].astype(float), chosen["weights"][t].astype(float)
        samples = belief_samples(st, w, st.shape[1], t)                  # (10, N, 5)
        draw_axes(panels[1], samples.transpose(1, 0, 2))
        draw_axes(panels[2], chosen["map"][t][None].astype(float), thickness=3)
        for p, title in zip(panels, ("proposals", "belief samples", "most likely")):
            cv2.putText(p, title, (10, 25), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (255, 255, 255), 2)
        path = run_dir / "figures" / f"nbp2d_{t:05d}.png"
        path.parent.mkdir(exist_ok=True)
        cv2.imwrite(str(path), np.hstack(panels))
        paths.append(path)
    return paths


def nbp2d_accuracy(run_dir: Path, truth_path: Path) -> dict:
    """2D error (px) of ``map/markers2d`` against truth ``markers2d``: ``mean_px`` as
    labelled, ``mirror_px`` up to a left/right exchange (:func:`eval_job.errors_2d`)."""
    from .eval_job import errors_2d
    with h5py.File(Path(run_dir) / OUT_NAME, "r") as f:
        est = f["map/markers2d"][()]
    with h5py.File(truth_path, "r") as f:
        gt = f["markers2d"][()]
    if gt.shape != est.shape:
        raise InputError(f"{truth_path}: markers2d has shape {gt.shape}, the run {est.shape}")
    return errors_2d(est, gt)
