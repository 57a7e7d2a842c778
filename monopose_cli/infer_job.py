"""``monopose infer``: proposals -> nbp2d -> predict-moe -> track into one run folder,
with the action's models (trained first when missing). Every stage is cached and
resumable, so a rerun after a crash continues where it stopped."""
from __future__ import annotations

import time
from pathlib import Path

from stages.body.camera import load_camera
from stages.errors import InputError

from . import artifacts, jobs
from .config import ActionConfig
from .labels import read_labels
from .moe_job import run_predict_moe
from .nbp2d_job import run_nbp2d
from .proposals_job import probe_video, run_proposals
from .track_job import read_heading, run_track


def model_paths(cfg: ActionConfig, models_dir: Path) -> tuple[Path, Path]:
    """The pipeline's MoE and 2D limb model of an action: ``ACTION_noisy2d.h5`` (the MoE
    trained on 2D inputs perturbed like the 2D stage's errors, ``predict.train_noise_px``)
    and ``body2d_ACTION.h5``."""
    return (models_dir / f"{cfg.action}_noisy2d.h5",
            models_dir / f"body2d_{cfg.action}.h5")


def noisy_config(cfg: ActionConfig) -> ActionConfig:
    """The action's config with the training inputs perturbed for the pipeline's MoE."""
    import dataclasses
    views = dataclasses.replace(cfg.views, noise_px=cfg.predict.train_noise_px)
    return dataclasses.replace(cfg, views=views)


def _usable_moe(path: Path) -> bool:
    try:
        artifacts.load_temporal_rates(path)
        read_heading(path)               # present, and on this version's time scale
        artifacts.load_limb_library(path)
        return True
    except InputError:
        return False


def ensure_models(cfg: ActionConfig, models_dir: Path, mocap: Path) -> tuple[Path, Path]:
    """The action's models, trained (with a message on stderr) when missing."""
    moe_path, limbs_path = model_paths(cfg, models_dir)
    if not mocap.is_file():
        jobs.say(f"infer: importing the mocap clips into {mocap}")
        jobs.build_mocap(mocap)
    if not moe_path.is_file() or not _usable_moe(moe_path):
        jobs.say(f"infer: training the {cfg.action} Mixture of Experts on noisy 2D inputs "
                 f"into {moe_path} (once; about a minute)")
        jobs.train_moe(noisy_config(cfg), mocap, moe_path)
    if not limbs_path.is_file():
        jobs.say(f"infer: training the {cfg.action} 2D limb model into {limbs_path} (once)")
        jobs.train_limbs(cfg, mocap, limbs_path)
    return moe_path, limbs_path


def run_infer(video: Path, camera: Path, background: Path | None, cfg: ActionConfig,
              out: Path, models_dir: Path, mocap: Path, n_jobs: int = -1,
              force: bool = False, progress: bool = True,
              labels: Path | None = None) -> dict:
    """The four inference stages on one video; returns where the results are, the
    seconds each stage took and the track's image fit (``track_job.fit_summary``).
    ``labels``: labelled frames for the 2D stage (:mod:`monopose_cli.labels`), checked
    before any stage runs."""
    if labels is not None:
        read_labels(labels, probe_video(Path(video), load_camera(Path(camera)), 0)[0].n_frames)
    moe_path, limbs_path = ensure_models(cfg, Path(models_dir), Path(mocap))
    seconds = {}
    t0 = time.perf_counter()
    r = run_proposals(video, camera, out, background, jobs=n_jobs, force=force,
                      progress=progress)
    seconds["proposals"] = time.perf_counter() - t0
    n = r["frames"]
    for name, step in (
            ("nbp2d", lambda: run_nbp2d(out, limbs_path, cfg.nbp2d, n_jobs, force, progress,
                                        labels_path=labels)),
            ("predict-moe", lambda: run_predict_moe(out, moe_path, cfg.predict, n_jobs, force,
                                                    progress)),
            ("track", lambda: run_track(out, moe_path, cfg.track, cfg.chamfer, n_jobs, force,
                                        progress))):
        t0 = time.perf_counter()
        last = step()
        seconds[name] = time.perf_counter() - t0
    total = sum(seconds.values())
    fit = {k: last[k] for k in ("fit_median_px", "poor_frames", "fit_frames", "radius_scale",
                                "measured_radius_scale") if k in last}
    return {"out": str(out), "frames": n, "seconds": seconds, "total_seconds": total,
            "track": str(Path(out) / "track.h5"), "models": [str(moe_path), str(limbs_path)],
            **fit}
