"""What each command does: read inputs, call the stages, write artifacts.

The Typer commands in :mod:`monopose_cli.app` only parse options and call these.
"""
from __future__ import annotations

import csv
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from stages import lift3d, lift_eval, mocap
from stages.body.camera import load_camera
from stages.body.skeleton import MARKER_NAMES, N_PARTS, forward_kinematics
from stages.errors import InputError
from stages.lift3d import ViewSampling
from stages.moe import ConvergenceWarning

from . import artifacts, plots
from .config import ActionConfig

DEFAULT_MOCAP = Path("build/mocap.h5")


def say(msg: str) -> None:
    """A progress message on stderr (stdout is kept for results)."""
    print(msg, file=sys.stderr, flush=True)


# ---------------------------------------------------------------------- data
def build_mocap(out: Path, clip_files: list[Path] = (), action: str | None = None) -> list:
    """Import the embedded clips and any given clip files into ``out``."""
    clips = mocap.read_default_clips()
    known = {c.name for c in clips}
    for p in clip_files:
        c = mocap.read_clip(p, action=action)
        if c.name in known:
            raise InputError(f"{p}: a clip named '{c.name}' is already in the mocap set")
        clips.append(c)
        known.add(c.name)
    artifacts.write_mocap(out, clips, {"clips": [c.source for c in clips],
                                       "action": action})
    return clips


def load_mocap(path: Path) -> list:
    """The clips of ``mocap.h5``, importing the embedded default first if it is missing."""
    if not path.exists():
        say(f"{path} not found: importing the embedded mocap clips first")
        build_mocap(path)
    return artifacts.read_mocap(path)


def action_clips(clips: list, action: str, split: str) -> list:
    chosen = [c for c in clips if c.action == action and c.split == split]
    if not chosen:
        raise InputError(f"no {split} clips for action '{action}' in the mocap file")
    return chosen


# ------------------------------------------------------------------ train-moe
def train_moe(cfg: ActionConfig, mocap_path: Path, out: Path) -> dict:
    """Train p(theta|X) and p(Gamma|X) for ``cfg.action`` and save them to ``out``."""
    clips = action_clips(load_mocap(mocap_path), cfg.action, "train")
    poses = np.concatenate([c.Y for c in clips])
    t0 = time.perf_counter()
    pairs = lift3d.training_pairs(poses, cfg.views, cfg.moe.part_scale)
    say(f"train-moe {cfg.action}: {len(poses)} poses from {len(clips)} clips, "
        f"{len(pairs.features)} (X, Y) pairs")
    m = cfg.moe
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ConvergenceWarning)
        predictor = lift3d.fit_predictor(pairs, m.theta_experts, m.theta_ridge,
                                         m.gamma_experts, m.gamma_ridge, m.max_iter, m.seed,
                                         m.part_scale)
    for w in caught:
        say(f"train-moe: warning: {w.message} (raise moe.max_iter to run EM longer)")
    seconds = time.perf_counter() - t0
    from stages.limbs3d import limb_library
    from stages.track3d import HEADING_SMOOTH_S, heading_model, temporal_rates
    rates = temporal_rates([c.Y for c in clips], [c.fps for c in clips])
    heading = heading_model([c.Y for c in clips], [c.fps for c in clips])
    predictor.ground_height = lift3d.lowest_ankle_height(poses)
    predictor.ground_weight = m.ground_weight
    artifacts.save_predictor(out, predictor, cfg.to_dict(),
                             artifacts.file_hash(mocap_path),
                             extra={"action": cfg.action, "train_seconds": seconds,
                                    "train_clips": json.dumps([c.name for c in clips])},
                             temporal_rates=rates,
                             heading=(heading.speed, heading.sigma, HEADING_SMOOTH_S),
                             limb_library=limb_library(poses, m.limb_library, m.seed))
    return {"action": cfg.action, "pairs": len(pairs.features), "seconds": seconds,
            "theta_iterations": predictor.theta_model.n_iter_,
            "gamma_iterations": predictor.gamma_model.n_iter_, "out": str(out)}


# ------------------------------------------------------------------- eval-moe
def _eval_cameras(cfg: ActionConfig, clips: list) -> dict:
    e = cfg.eval
    return {c.name: lift_eval.ring_cameras(c.Y, e.azimuths, e.elevation_deg, e.distance_m,
                                           e.focal, e.width, e.height) for c in clips}


def eval_moe(model_path: Path, mocap_path: Path, plot: Path | None) -> dict:
    """eval-moe: the MoE and the two baselines on the action's test clips."""
    predictor, cfg_dict = artifacts.load_predictor(model_path)
    cfg = _config_from_dict(cfg_dict)
    all_clips = load_mocap(mocap_path)
    test = action_clips(all_clips, cfg.action, "test")
    train = action_clips(all_clips, cfg.action, "train")
    pairs = lift3d.training_pairs(np.concatenate([c.Y for c in train]), cfg.views,
                                  cfg.moe.part_scale)
    m = cfg.moe
    say(f"eval-moe {cfg.action}: fitting the ridge baseline (M = 1)")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        ridge = lift3d.fit_predictor(pairs, 1, m.theta_ridge, 1, m.gamma_ridge, m.max_iter,
                                     m.seed, m.part_scale)
    predictors = {"moe": predictor, "ridge": ridge,
                  "nearest": lift_eval.NearestNeighbour(pairs, m.part_scale),
                  "moe_refined": lift_eval.Refined(predictor)}
    cameras = _eval_cameras(cfg, test)
    results = lift_eval.evaluate_predictors(predictors, [(c.name, c.Y) for c in test], cameras)
    n_frames = sum(len(c.Y) for c in test) * cfg.eval.azimuths
    results["moe"]["frames_per_second"] = lift_eval.prediction_speed(
        predictor, test[0].Y, cameras[test[0].name][0])
    results["info"] = {"action": cfg.action, "test_clips": [c.name for c in test],
                       "views": cfg.eval.azimuths, "frames": n_frames, "model": str(model_path)}
    if plot is not None:
        plots.per_frame_errors({k: results[k] for k in ("moe", "ridge", "nearest",
                                                        "moe_refined")}, plot,
                               f"{cfg.action}: 2D ground truth -> 3D, test clips "
                               f"{', '.join(c.name for c in test)}, {cfg.eval.azimuths} views")
    return results


def _config_from_dict(d: dict) -> ActionConfig:
    from .config import EvalConfig, LimbsConfig, MoeConfig, SweepConfig
    conv = lambda cls, v: cls(**{k: tuple(x) if isinstance(x, list) else x
                                 for k, x in v.items()})
    return ActionConfig(action=d["action"], views=conv(ViewSampling, d["views"]),
                        moe=conv(MoeConfig, d["moe"]), eval=conv(EvalConfig, d["eval"]),
                        sweep=conv(SweepConfig, d["sweep"]),
                        limbs=conv(LimbsConfig, d.get("limbs", {})))
    # (the inference sections are not needed to rebuild a model's training config)


# ---------------------------------------------------------------- train-limbs
def train_limbs(cfg: ActionConfig, mocap_path: Path, out: Path) -> dict:
    """Learn the action's view-based 2D loose-limbed model (§4.3) into ``out``."""
    from stages import limbs2d
    clips = action_clips(load_mocap(mocap_path), cfg.action, "train")
    poses = np.concatenate([c.Y for c in clips])
    lc = cfg.limbs
    views = ViewSampling(**{**cfg.views.__dict__, "views_per_pose": lc.views_per_pose,
                            "seed": lc.seed})
    t0 = time.perf_counter()
    model = limbs2d.fit_limb_model(poses, limbs2d.LimbTraining(
        views=views, components=lc.components, overlap_fraction=lc.overlap_fraction,
        seed=lc.seed))
    seconds = time.perf_counter() - t0
    artifacts.save_limb_model(out, model, cfg.to_dict(), artifacts.file_hash(mocap_path),
                              extra={"action": cfg.action, "train_seconds": seconds})
    return {"action": cfg.action, "poses": len(poses), "seconds": seconds, "out": str(out),
            "occlusion_pairs": int(model.can_occlude.sum())}


def format_eval_table(results: dict) -> str:
    """The eval-moe results as a text table."""
    lines = ["moe: E[Y|X] of the Mixture of Experts; ridge: one expert (M = 1); nearest: "
             "nearest training pair; moe_refined: E[Y|X] then fitted to the 2D part endpoints",
             f"eval-moe {results['info']['action']}: {results['info']['frames']} frames "
             f"({', '.join(results['info']['test_clips'])} x {results['info']['views']} views)",
             f"{'method':<10}{'abs mm':>9}{'rel mm':>9}{'PA mm':>9}"]
    for k in ("moe", "ridge", "nearest", "moe_refined"):
        r = results[k]
        lines.append(f"{k:<10}{r['mean_mm']:9.1f}{r['rel_mm']:9.1f}{r['pa_mm']:9.1f}")
    lines.append("per marker (moe, absolute mm): " + ", ".join(
        f"{n} {v:.0f}" for n, v in results["moe"]["per_marker_mm"].items()))
    lines.append(f"prediction speed (E[Y|X]): {results['moe']['frames_per_second']:.0f} "
                 "frames/s")
    return "\n".join(lines)


# ------------------------------------------------------------------ sweep-moe
def sweep_moe(cfg: ActionConfig, mocap_path: Path, out_csv: Path, plot: Path) -> list[dict]:
    """Fig. 5: validation error vs experts and lambda, averaged over seeds.

    Trains on the action's train clips less one held-out *train* clip and measures
    on that clip: test clips are never touched.
    """
    train = action_clips(load_mocap(mocap_path), cfg.action, "train")
    names = [c.name for c in train]
    held = cfg.sweep.validation_clip or names[0]
    if held not in names:
        raise InputError(f"sweep.validation_clip: '{held}' is not a train clip of "
                         f"{cfg.action} ({', '.join(names)})")
    fit_poses = np.concatenate([c.Y for c in train if c.name != held])
    val = next(c for c in train if c.name == held)
    cams = lift_eval.ring_cameras(val.Y, cfg.eval.azimuths, cfg.eval.elevation_deg,
                                  cfg.eval.distance_m, cfg.eval.focal, cfg.eval.width,
                                  cfg.eval.height)
    rows = []
    from stages.moe import MixtureOfExperts
    for seed in range(cfg.sweep.seeds):
        views = ViewSampling(**{**cfg.views.__dict__, "seed": seed,
                                "views_per_pose": cfg.sweep.views_per_pose})
        pairs = lift3d.training_pairs(fit_poses, views, cfg.moe.part_scale)
        for M in cfg.sweep.experts:
            for lam in cfg.sweep.ridges:
                t0 = time.perf_counter()
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    th = MixtureOfExperts(M, lam, cfg.sweep.max_iter, random_state=seed).fit(
                        pairs.features, pairs.theta)
                    ga = MixtureOfExperts(M, lam, cfg.sweep.max_iter, random_state=seed).fit(
                        pairs.features, pairs.gamma)
                et, eg = lift_eval.component_errors(th, ga, val.Y, cams, cfg.moe.part_scale)
                rows.append({"seed": seed, "experts": M, "ridge": lam, "theta_mm": et,
                             "gamma_mm": eg, "seconds": time.perf_counter() - t0})
                say(f"sweep {cfg.action} seed {seed} M={M:<3} lambda={lam:<8g} "
                    f"theta {et:6.1f} mm  Gamma {eg:6.1f} mm")
    mean_rows = []
    for M in cfg.sweep.experts:
        for lam in cfg.sweep.ridges:
            sel = [r for r in rows if r["experts"] == M and r["ridge"] == lam]
            mean_rows.append({"experts": M, "ridge": lam,
                              "theta_mm": float(np.mean([r["theta_mm"] for r in sel])),
                              "gamma_mm": float(np.mean([r["gamma_mm"] for r in sel])),
                              "seeds": len(sel), "validation_clip": held})
    out_csv.parent.mkdir(parents=True, exist_ok=True)
    with open(out_csv, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(mean_rows[0]))
        w.writeheader()
        w.writerows(mean_rows)
    plots.sweep_curves(mean_rows, plot, f"{cfg.action}: validation on held-out train clip "
                       f"{held}, mean of {cfg.sweep.seeds} seeds")
    return mean_rows


# ---------------------------------------------------------------- predict-moe
def read_states(path: Path) -> tuple[np.ndarray, Path | None]:
    """2D part states X (T, 10, 5) from an HDF5 file with a dataset ``X``."""
    import h5py
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    try:
        with h5py.File(path, "r") as f:
            if "X" not in f:
                raise InputError(f"{path}: no dataset 'X' of 2D part states (T x 10 x 5)")
            X = f["X"][()]
    except OSError:
        raise InputError(f"{path}: not an HDF5 file") from None
    if X.ndim != 3 or X.shape[1:] != (N_PARTS, 5):
        raise InputError(f"{path}: 'X' has shape {X.shape}, expected (T, {N_PARTS}, 5)")
    if not np.all(np.isfinite(X)):
        raise InputError(f"{path}: 'X' has non-finite values")
    return X.astype(float), None


def predict_moe(input_path: Path, model_path: Path, camera_path: Path, out: Path,
                n_samples: int, seed: int) -> dict:
    """3D proposals from a file of 2D poses: E[Y|X] and samples of p(Y|X)."""
    predictor, cfg = artifacts.load_predictor(model_path)
    camera = load_camera(camera_path)
    X, _ = read_states(input_path)
    expected = predictor.predict(X, camera)
    rng = np.random.default_rng(seed)
    samples = predictor.sample(X, camera, n_samples, rng)
    markers = forward_kinematics(expected).markers * 1000
    with artifacts.atomic_h5(out) as f:
        artifacts.stamp(f, "predict-moe", {"model": cfg, "samples": n_samples, "seed": seed},
                        artifacts.file_hash(input_path, model_path, camera_path))
        f.create_dataset("expected", data=expected.astype(np.float32))
        f.create_dataset("samples", data=samples.astype(np.float32))
        d = f.create_dataset("markers3d", data=markers.astype(np.float32))
        d.attrs["names"] = json.dumps(list(MARKER_NAMES))
        d.attrs["units"] = "mm"
        f.create_dataset("done", data=np.ones(len(X), bool))
    result = {"frames": len(X), "samples": n_samples, "out": str(out)}
    truth = read_truth_markers(input_path)
    if truth is not None and truth.shape == markers.shape:
        from stages.evaluate import error_summary
        result["truth"] = error_summary(markers, truth)
    return result


def read_truth_markers(path: Path) -> np.ndarray | None:
    """The ``markers`` (T, 15, 3) mm of a truth file, if the file has them."""
    import h5py
    with h5py.File(path, "r") as f:
        return f["markers"][()].astype(float) if "markers" in f else None
