"""The person's width, measured in the video: the scale of the body model's radii that
best explains the image edges at the tracked poses.

The tapered cylinders' radii (:data:`stages.body.skeleton.PART_RADII`) are one body's.
A person who is broader, or wears looser clothes, makes a wider silhouette, and the
Chamfer likelihood (:mod:`stages.chamfer`) explains wider parts with nearer ones: a
body 15% broader than the model is tracked about 2% (100 mm at 5 m) too near the
camera. Lengths and widths scale alike with depth, widths alone with the radius
scale rho, so the two are told apart: with the poses held where the tracker put
them, the edge term (outline points on image edges) is scanned over rho,

    rho* = argmin_rho  sum_t  D_edge(Y_t; rho),

and the tracker's last rounds run with the radii times rho*. The edge term alone is
used because it is symmetric in the width (an outline too far in or too far out
both miss the edge); the coverage term charges only a body too narrow and the
silhouette term only one too wide, so with imperfect poses their sum leans wide.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from . import chamfer
from .body.camera import Camera

#: The radius scales searched: the body's radii 0.7 to 1.6 times the model's.
SCALES = np.round(np.arange(0.7, 1.6 + 1e-9, 0.025), 3)


def edge_costs(Y: np.ndarray, camera: Camera, feats: list[chamfer.ChamferFeatures],
               config: chamfer.ChamferConfig, scales: np.ndarray = SCALES) -> np.ndarray:
    """The edge term D_edge (px) of each frame's pose at each radius scale.

    Parameters
    ----------
    Y : ndarray of shape (T, 47)
        One pose per frame.
    feats : list of T ChamferFeatures
    scales : ndarray of shape (S,)
        Radius scales (absolute: ``config.radius_scale`` is not applied).

    Returns
    -------
    ndarray of shape (T, S)
    """
    scales = np.asarray(scales, float)
    out = np.zeros((len(Y), len(scales)))
    ends, radii, depth = chamfer.projected_parts(np.atleast_2d(Y), camera)   # (T, P, ...)
    S = len(scales)
    no_samples = np.zeros((0, 2))      # the coverage term is not wanted: skip its work
    for t, f in enumerate(feats):      # one frame's S widths in one vectorised pass
        d = chamfer.part_distances(np.repeat(ends[t][None], S, 0),
                                   scales[:, None, None] * radii[t][None],
                                   dataclasses.replace(f, fg_points=no_samples), config,
                                   depth=np.repeat(depth[t][None], S, 0),
                                   dtype=np.float32)
        out[t] = np.where(d.bad, config.truncate_px, chamfer.edge_term(d))
    return out


def parabola_minimum(cost: np.ndarray, grid: np.ndarray) -> float:
    """The minimum of ``cost`` (S,) over an even ``grid`` (S,), refined by the parabola
    through the lowest grid point and its two neighbours (the grid point itself at
    either end of the grid)."""
    i = int(np.argmin(cost))
    if i == 0 or i == len(grid) - 1:
        return float(grid[i])
    a, b, c = cost[i - 1:i + 2]
    curvature = a - 2 * b + c
    step = grid[1] - grid[0]
    shift = 0.5 * (a - c) / curvature if curvature > 0 else 0.0
    return float(grid[i] + step * np.clip(shift, -0.5, 0.5))


def estimate_radius_scale(Y: np.ndarray, camera: Camera, feats: list[chamfer.ChamferFeatures],
                          config: chamfer.ChamferConfig, scales: np.ndarray = SCALES
                          ) -> tuple[float, np.ndarray]:
    """rho* = argmin_rho sum_t D_edge(Y_t; rho) over the given frames.

    Parameters
    ----------
    Y : ndarray of shape (T, 47)
        The tracked poses of the frames that show the person.
    feats : list of T ChamferFeatures

    Returns
    -------
    rho : float
        The radius scale (within ``scales``' range).
    cost : ndarray of shape (S,)
        The mean edge term (px) over the frames at each of ``scales``.
    """
    if len(Y) == 0:
        return float(config.radius_scale), np.full(len(scales), np.nan)
    cost = edge_costs(Y, camera, feats, config, scales).mean(axis=0)
    return parabola_minimum(cost, np.asarray(scales, float)), cost
