"""The Chamfer likelihood of poses that differ from one pose in a few parts only.

The tracker's limb re-seating (:mod:`stages.limbs3d`) scores a frame's pose with one
limb replaced by each of ~120 library configurations: only that limb's two parts move.
The three Chamfer terms of :func:`stages.chamfer.chamfer_costs` split over the parts,

    D_sil  = (sum_U l_fg + sum_C l_fg) / n_inner
    D_cov  = mean_k min(min_U d_k, min_C d_k)
    D_edge = (sum_U l_e v + sum_C l_e v) / (sum_U v + sum_C v)

with U the unchanged parts and C the changed ones; an unchanged part's outline point is
visible (v) unless a nearer unchanged part or a nearer changed part covers it. So the
unchanged parts' sample points, their reads of the distance maps, the foreground
samples' distances to them and their occlusion of each other are computed once, from
the first pose, and every pose costs its changed parts' terms: about a quarter of the
work of the whole body for a limb. The same reads as ``chamfer_costs`` (nearest pixel,
float32 point-to-part distances), summed in another order (float32 reads summed in
float64: the same sums).
"""
from __future__ import annotations

import numpy as np

from .body.camera import Camera
from .chamfer import (ChamferConfig, ChamferFeatures, _lookup, occluded, projected_parts,
                      sample_points, segment_distance, weigh_costs)


def changed_parts_costs(Y: np.ndarray, changed, camera: Camera, feats: ChamferFeatures,
                        config: ChamferConfig = ChamferConfig(),
                        points: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The Chamfer terms of :func:`stages.chamfer.chamfer_costs` (px) of poses Y whose
    parts other than ``changed`` are those of Y[0].

    Parameters
    ----------
    Y : ndarray of shape (N, 47)
        Poses that differ from Y[0] only in the parts ``changed`` (e.g. Y[0] and Y[0]
        with one limb in other configurations).
    changed : sequence of int
        The parts (indices into :data:`stages.body.skeleton.PART_NAMES`) that differ.
    points : ndarray of shape (N, 16, 3), optional
        Y's forward-kinematics points, if at hand.

    Returns
    -------
    dict with ``silhouette``, ``coverage``, ``edge``, each of shape (N,)
    """
    ends, radii, depth = projected_parts(np.atleast_2d(Y), camera, points,
                                         config.radius_scale)
    N, P = ends.shape[:2]
    tau = config.truncate_px
    C = np.asarray(changed, int)
    U = np.setdiff1d(np.arange(P), C)
    e32, r32 = ends.astype(np.float32), radii.astype(np.float32)
    _, inner_u, out_u = sample_points(ends[:1, U], radii[:1, U], config)        # (1, ...)
    _, inner_c, out_c = sample_points(ends[:, C], radii[:, C], config)          # (N, ...)
    read = lambda image, pts: np.minimum(_lookup(image, pts, tau, feats.origin), tau)
    # D_sil: the unchanged parts' interior points once
    n_inner = P * config.along * config.across
    sil = (read(feats.fg_dist, inner_u).sum() + read(feats.fg_dist, inner_c).sum(1)) / n_inner
    # D_cov: each foreground sample's distance to the body, min over U once
    K = len(feats.fg_points)
    if K:
        q = feats.fg_points.astype(np.float32)
        d_u = segment_distance(q[None], e32[:1, U], r32[:1, U]).min(axis=-1)     # (1, K)
        d_c = segment_distance(np.broadcast_to(q, (N, K, 2)), e32[:, C],
                               r32[:, C]).min(axis=-1)                           # (N, K)
        cov = np.minimum(np.maximum(np.minimum(d_u, d_c), 0), tau).astype(float).mean(1)
    else:
        cov = np.zeros(N)
    # D_edge: the unchanged parts' outline hidden among themselves once, by the changed
    # parts per pose; the changed parts' outline by every part
    n_out = out_u.shape[1] // len(U)
    owner_u = np.repeat(np.arange(len(U)), n_out)
    out_u32, depth_u = out_u.astype(np.float32), depth[:1, U]
    hidden_u = occluded(out_u32, depth_u[:, owner_u], e32[:1, U], r32[:1, U], depth_u,
                        owner_u, group=n_out) | occluded(
        out_u32, depth_u[:, owner_u], e32[:, C], r32[:, C], depth[:, C],
        group=n_out)                                                             # (N, Qu)
    owner_c = C[np.repeat(np.arange(len(C)), n_out)]
    hidden_c = occluded(out_c.astype(np.float32), depth[:, owner_c], e32, r32, depth,
                        owner_c, group=n_out)                                    # (N, Qc)
    num = (read(feats.edge_dist, out_u) * ~hidden_u).sum(1) + \
        (read(feats.edge_dist, out_c) * ~hidden_c).sum(1)
    edge = num / np.maximum((~hidden_u).sum(1) + (~hidden_c).sum(1), 1)
    bad = ~np.all(np.isfinite(ends), axis=(1, 2, 3))
    costs = {"silhouette": sil, "coverage": cov, "edge": edge}
    return {k: np.where(bad, tau, v) for k, v in costs.items()}


def changed_parts_log_likelihood(Y: np.ndarray, changed, camera: Camera,
                                 feats: ChamferFeatures,
                                 config: ChamferConfig = ChamferConfig(),
                                 points: np.ndarray | None = None) -> np.ndarray:
    """log phi(I | Y) (N,) of :func:`stages.chamfer.log_likelihood`, for poses Y (N, 47)
    that differ from Y[0] only in the parts ``changed`` (:func:`changed_parts_costs`)."""
    return -weigh_costs(changed_parts_costs(Y, changed, camera, feats, config, points),
                        config) / config.sigma_px
