"""Evaluating the 2D-to-3D mapping from ground-truth 2D (paper §7, Figs. 5-6).

The action's test clips are seen from a ring of cameras; the true 2D states X of
each frame go through a predictor, and the predicted 3D markers are compared to
the truth. Two baselines share the interface: a single ridge regression (a MoE
with M = 1) and nearest neighbour in the training pairs.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .body import quaternion as quat
from .body.camera import Camera, orbit_camera
from .body.skeleton import GAMMA, THETA, forward_kinematics
from .body.state2d import states_from_pose
from .evaluate import error_summary, marker_errors, pelvis_relative
from .lift3d import (N_JOINT_QUATS, PosePredictor, TrainingPairs, expected_quaternions,
                     fit_predictor, image_features, training_pairs, ViewSampling)


@dataclass
class NearestNeighbour:
    """The 3D pose of the training pair whose standardised features are nearest."""

    pairs: TrainingPairs
    part_scale: bool = False

    def __post_init__(self):
        self._mean = self.pairs.features.mean(axis=0)
        self._std = self.pairs.features.std(axis=0) + 1e-12
        self._tree = cKDTree((self.pairs.features - self._mean) / self._std)

    def predict(self, X: np.ndarray, camera: Camera) -> np.ndarray:
        feats, R_v, ends_v = image_features(X, camera, self.part_scale)
        _, idx = self._tree.query((feats - self._mean) / self._std)
        helper = PosePredictor(None, None, self.part_scale)
        return helper.to_world(self.pairs.theta[idx], self.pairs.gamma[idx], R_v, ends_v,
                               camera)


@dataclass
class Refined:
    """A predictor's expected pose, then fitted to the 2D part endpoints."""

    predictor: PosePredictor
    sigma_px: float = 2.0

    def predict(self, X: np.ndarray, camera: Camera) -> np.ndarray:
        return self.predictor.predict_refined(X, camera, self.sigma_px)


def ring_cameras(poses: np.ndarray, azimuths: int, elevation_deg: float, distance_m: float,
                 focal: float, width: int, height: int) -> list[Camera]:
    """Fixed cameras evenly around a clip, looking at its mean pelvis position."""
    target = poses[:, :3].mean(axis=0)
    return [orbit_camera(target, a, elevation_deg, distance_m, width, height, focal)
            for a in np.arange(azimuths) * 360.0 / azimuths]


def evaluate_predictors(predictors: dict, clips: list, cameras: dict) -> dict:
    """Errors of each predictor on each clip and camera.

    Parameters
    ----------
    predictors : name -> object with ``predict(X, camera) -> Y (N, 47)``
    clips : list of (name, Y (T, 47))
    cameras : clip name -> list of Camera

    Returns
    -------
    dict name -> summary (see :func:`stages.evaluate.error_summary`) over all
    frames of all clips and views, plus ``per_view`` (clip/azimuth -> mean/rel/pa).
    """
    out = {}
    for pname, pred in predictors.items():
        est, gt, per_view = [], [], {}
        for cname, Y in clips:
            truth = forward_kinematics(Y).markers * 1000
            for v, cam in enumerate(cameras[cname]):
                m = forward_kinematics(pred.predict(states_from_pose(Y, cam), cam)).markers
                est.append(m * 1000)
                gt.append(truth)
                s = error_summary(est[-1], truth)
                per_view[f"{cname}@{v}"] = {k: s[k] for k in ("mean_mm", "rel_mm", "pa_mm")}
        summary = error_summary(np.concatenate(est), np.concatenate(gt))
        summary["per_view"] = per_view
        out[pname] = summary
    return out


def prediction_speed(predictor, poses: np.ndarray, camera: Camera,
                     n_frames: int = 20000) -> float:
    """Frames per second of ``predictor.predict`` on one batch of ``n_frames`` frames
    (the clip's true 2D states, tiled)."""
    import time
    X = states_from_pose(poses, camera)
    X = np.tile(X, (int(np.ceil(n_frames / len(X))), 1, 1))[:n_frames]
    t0 = time.perf_counter()
    predictor.predict(X, camera)
    return n_frames / (time.perf_counter() - t0)


# ----------------------------------------------------------------- Fig. 5
def component_errors(model_theta, model_gamma, poses: np.ndarray, cameras: list[Camera],
                     part_scale: bool = False) -> tuple[float, float]:
    """Fig. 5's two figures, in mm of pelvis-relative marker error.

    (a) E[theta|X] with the true orientation, (b) E[Gamma|X] with the true joint
    angles. Either model may be None (its figure is then NaN).
    """
    err_t, err_g = [], []
    truth = pelvis_relative(forward_kinematics(poses).markers)
    for cam in cameras:
        feats, R_v, _ = image_features(states_from_pose(poses, cam), cam, part_scale)
        if model_theta is not None:
            Y = poses.copy()
            Y[:, THETA] = expected_quaternions(model_theta, feats, N_JOINT_QUATS)
            err_t.append(marker_errors(pelvis_relative(forward_kinematics(Y).markers), truth))
        if model_gamma is not None:
            g = expected_quaternions(model_gamma, feats, 1)
            R_world = cam.R.T @ np.swapaxes(R_v, 1, 2) @ quat.to_matrix(g)
            Y = poses.copy()
            Y[:, GAMMA] = quat.from_matrix(R_world)
            err_g.append(marker_errors(pelvis_relative(forward_kinematics(Y).markers), truth))
    mean = lambda e: float(np.mean(e) * 1000) if e else float("nan")
    return mean(err_t), mean(err_g)
