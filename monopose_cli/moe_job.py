"""``monopose predict-moe RUN/``: 3D proposals from the 2D beliefs of ``RUN/nbp2d.h5``
into ``RUN/moe.h5`` (per frame, resumable, parallel)."""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stages.body.camera import Camera
from stages.body.skeleton import MARKER_NAMES, Y_DIM, forward_kinematics
from stages.lift3d import BeliefSampling as MoeRunConfig
from stages.lift3d import PosePredictor, proposals_from_beliefs

from . import artifacts
from .proposals_job import check_frame_count, read_run_inputs
from .runner import frame_rng, run_per_frame

OUT_NAME = "moe.h5"
STAGE = "predict-moe"


@dataclass
class MoeTask:
    """The per-frame work: E[Y | X_map] and proposals from the beliefs."""

    predictor: PosePredictor
    camera: Camera
    config: MoeRunConfig
    X_map: np.ndarray          # (T, 10, 5)
    states: np.ndarray         # (T, 10, N, 5)
    weights: np.ndarray        # (T, 10, N)
    joint: np.ndarray | None = None   # (T, S, 10, 5) whole-pose draws, if nbp2d made any

    def __call__(self, frames: list[int]) -> dict[str, np.ndarray]:
        expected = self.predictor.predict(self.X_map[frames], self.camera)      # (F, 47)
        samples = np.stack([
            proposals_from_beliefs(self.predictor, self.X_map[t], self.states[t],
                                   self.weights[t], self.camera, self.config.poses_2d,
                                   self.config.per_pose, self.config.mirror,
                                   frame_rng(self.config.seed, t),
                                   None if self.joint is None else self.joint[t])
            for t in frames])
        S = samples.shape[1]
        return {"expected": expected, "markers3d": forward_kinematics(expected).markers * 1e3,
                "samples": samples, "weights": np.full((len(frames), S), 1.0 / S)}


def read_nbp2d(run_dir: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                         np.ndarray | None, str]:
    """The most likely 2D poses, belief states and weights of ``RUN/nbp2d.h5``, and its
    whole-pose draws ``beliefs/joint`` (T, S, 10, 5) when it has any (else None)."""
    path = Path(run_dir) / "nbp2d.h5"
    with artifacts.open_artifact(path, "nbp2d") as f:
        out = (f["map/X"][()].astype(float), f["beliefs/states"][()].astype(float),
               f["beliefs/weights"][()].astype(float),
               f["beliefs/joint"][()].astype(float) if "beliefs/joint" in f else None)
    return out + (artifacts.file_hash(path),)       # its content: any change re-runs this


def action_predict_config(action: str | None) -> MoeRunConfig:
    """The ``[predict]`` settings of an action's config (the defaults for no known
    action)."""
    from .config import ACTIONS, load_config
    return load_config(action).predict if action in ACTIONS else MoeRunConfig()


def run_predict_moe(run_dir: Path, model_path: Path, config: MoeRunConfig, jobs: int = -1,
                    force: bool = False, progress: bool = True) -> dict:
    """3D proposals for every frame of a run: ``RUN/moe.h5`` with ``expected`` (T, 47),
    ``markers3d`` (T, 15, 3) mm of the expected pose, ``samples`` (T, S, 47) and
    ``weights`` (T, S)."""
    run_dir = Path(run_dir)
    _, camera, _, info = read_run_inputs(run_dir)
    X_map, states, weights, joint, nbp_hash = read_nbp2d(run_dir)
    check_frame_count(run_dir / "nbp2d.h5", len(X_map), info)
    predictor, model_cfg = artifacts.load_predictor(model_path)
    if config.ground_weight is None:     # the model's action config says
        config = dataclasses.replace(
            config, ground_weight=action_predict_config(model_cfg.get("action")).ground_weight)
    if config.ground_weight >= 0:
        predictor.ground_weight = config.ground_weight
    cfg = {"predict_moe": dataclasses.asdict(config), "model_action": model_cfg.get("action")}
    inputs = nbp_hash + artifacts.file_hash(model_path)
    S = config.n_samples
    out = run_per_frame(
        run_dir / OUT_NAME, STAGE, cfg, inputs, len(X_map),
        MoeTask(predictor, camera, config, X_map, states, weights, joint),
        {"expected": ((Y_DIM,), np.float64), "markers3d": ((15, 3), np.float32),
         "samples": ((S, Y_DIM), np.float32), "weights": ((S,), np.float32)},
        jobs=jobs, chunk=16, progress=progress, force=force,
        attrs={"markers3d": {"names": json.dumps(list(MARKER_NAMES)), "units": "mm"}})
    return {"out": str(out), "frames": len(X_map), "samples": S}
