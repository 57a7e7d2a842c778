"""Evaluation on the 15 virtual markers (paper §7): errors in millimetres.

Three figures per frame and marker:
- absolute: Euclidean distance in the world frame,
- relative: after subtracting each pose's pelvis,
- Procrustes: after the similarity transform (rotation, translation, scale) that
  best aligns the estimate to the truth in least squares, per frame.
"""
from __future__ import annotations

import numpy as np

from .body.skeleton import MARKER_MIRROR, MARKER_NAMES


def marker_errors(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Distances (T, 15) between estimated and true markers (T, 15, 3)."""
    return np.linalg.norm(np.asarray(estimate, float) - np.asarray(truth, float), axis=-1)


def mirror_invariant_errors_2d(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Per-frame mean 2D error (T,) up to a left/right exchange of the whole body: the
    smaller of the error as labelled and with every left and right marker swapped.

    A silhouette hardly tells the left limbs from the right ones; this error shows how
    much of the labelled error is that exchange alone.

    Parameters
    ----------
    estimate, truth : ndarray of shape (T, 15, 2)
    """
    est, gt = np.asarray(estimate, float), np.asarray(truth, float)
    as_is = np.linalg.norm(est - gt, axis=-1).mean(axis=1)
    swapped = np.linalg.norm(est[:, list(MARKER_MIRROR)] - gt, axis=-1).mean(axis=1)
    return np.minimum(as_is, swapped)


def pelvis_relative(markers: np.ndarray) -> np.ndarray:
    """Markers (T, 15, 3) with each frame's pelvis moved to the origin."""
    return markers - markers[:, :1]


def procrustes_align(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """The estimate after the best similarity transform onto the truth, per frame.

    Umeyama's solution: with centred point sets E and G, the SVD U S V^T of
    G^T E gives R = U diag(1, 1, d) V^T (d fixing reflections), scale
    s = tr(diag(S) diag(1,1,d)) / ||E||^2, and aligned = s E R^T + mean(G).

    Parameters
    ----------
    estimate, truth : ndarray of shape (T, J, 3)
    """
    E = estimate - estimate.mean(axis=1, keepdims=True)
    G = truth - truth.mean(axis=1, keepdims=True)
    U, S, Vt = np.linalg.svd(np.einsum("tji,tjk->tik", G, E))
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.ones_like(S)
    D[:, 2] = d
    R = U @ (D[..., None] * Vt)
    s = np.sum(S * D, axis=1) / np.maximum(np.sum(E * E, axis=(1, 2)), 1e-12)
    return s[:, None, None] * np.einsum("tij,tkj->tki", R, E) + truth.mean(axis=1, keepdims=True)


def error_summary(estimate_mm: np.ndarray, truth_mm: np.ndarray) -> dict:
    """The three error figures for markers in millimetres (T, 15, 3).

    Returns
    -------
    dict with ``mean_mm``, ``rel_mm``, ``pa_mm`` (floats), ``per_marker_mm`` (name ->
    absolute error), ``per_frame_mm`` (list of absolute errors per frame) and the
    same per frame for the relative error (``per_frame_rel_mm``).
    """
    est, gt = np.asarray(estimate_mm, float), np.asarray(truth_mm, float)
    absolute = marker_errors(est, gt)
    relative = marker_errors(pelvis_relative(est), pelvis_relative(gt))
    aligned = marker_errors(procrustes_align(est, gt), gt)
    return {"mean_mm": float(absolute.mean()), "rel_mm": float(relative.mean()),
            "pa_mm": float(aligned.mean()),
            "per_marker_mm": {n: float(v) for n, v in zip(MARKER_NAMES, absolute.mean(0))},
            "per_frame_mm": absolute.mean(1).tolist(),
            "per_frame_rel_mm": relative.mean(1).tolist()}
