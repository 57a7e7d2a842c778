"""The person's own foreground: the 3D tracker's Chamfer likelihood (§6) explains the
silhouette of *one* person, but background subtraction also finds whatever else moves
or changed in the scene (another person walking by, a moved object, a light switched
on). The coverage term asks the body to explain every foreground pixel it samples, so
such pixels pull the tracked body toward them (nearer, to grow, or aside).

Here the foreground is cut to the person found by the 2D stage: the connected
foreground components that touch the 2D body (its part axes, drawn as thick lines,
over a few neighbouring frames so that one frame's misplaced limb does not cut the
person), and of those only the pixels within a margin of the 2D body (a passer-by
whose silhouette merges with the person's is cut at that margin).

Pure numpy/OpenCV; sizes in pixels, the margin relative to the person's 2D height.
"""
from __future__ import annotations

import cv2
import numpy as np


def person_heights(ends: np.ndarray) -> np.ndarray:
    """The 2D body's height (px) per frame: the vertical extent of its part axes,
    floored at half the video's median (a frame whose 2D pose collapsed still gets a
    usable margin). ``ends`` (T, P, 2, 2) -> (T,); NaN-free input assumed."""
    y = ends[..., 1].reshape(len(ends), -1)
    h = y.max(axis=1) - y.min(axis=1)
    return np.maximum(h, 0.5 * np.median(h))


def draw_axes(shape: tuple[int, int], ends: np.ndarray, thickness: int) -> np.ndarray:
    """A bool mask (H, W) with the part axes ``ends`` (..., 2, 2) (px) drawn as lines
    ``thickness`` px wide (OpenCV's line rasteriser)."""
    segments = ends.reshape(-1, 2, 2)
    segments = segments[np.isfinite(segments).all(axis=(1, 2))]
    canvas = np.zeros(shape, np.uint8)
    cv2.polylines(canvas, list(np.round(segments).astype(np.int32)), False, 1,
                  max(int(thickness), 1))
    return canvas > 0


def body_regions(shape: tuple[int, int], ends: np.ndarray, height: float, margin: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The 2D body's core and its wider region, bool masks (H, W).

    Parameters
    ----------
    shape : (H, W)
    ends : ndarray of shape (F, P, 2, 2)
        Part axes (px) of the frame and its neighbours.
    height : float
        The person's 2D height (px).
    margin : float
        The wide region's reach beyond the axes, in units of ``height``.

    Returns
    -------
    core : the axes drawn 0.1 height wide
    wide : the pixels within ``margin * height`` px (Euclidean) of the core
    """
    core = draw_axes(shape, ends, int(round(0.1 * height)))
    r = max(int(round(margin * height)), 1)
    return core, within_distance(core, r)


def grown_box(mask: np.ndarray, margin: int) -> tuple[slice, slice] | None:
    """The rows and columns of ``mask``'s (H, W) bounding box grown by ``margin`` px
    and clipped to the image; None when the mask is empty."""
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return None
    H, W = mask.shape
    return (slice(max(ys.min() - margin, 0), min(ys.max() + margin + 1, H)),
            slice(max(xs.min() - margin, 0), min(xs.max() + margin + 1, W)))


def dilate_disc(mask: np.ndarray, r: int) -> np.ndarray:
    """``mask`` (H, W) bool dilated by OpenCV's elliptic structuring element of radius
    ``r`` px; only the mask's bounding box grown by ``r`` is worked on (nothing beyond
    it can change), which makes a person-sized mask's dilation several times faster."""
    wide = np.zeros(mask.shape, bool)
    box = grown_box(mask, r)
    if box is None:
        return wide
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    wide[box] = cv2.dilate(mask[box].astype(np.uint8), kernel) > 0
    return wide


def within_distance(mask: np.ndarray, r: int) -> np.ndarray:
    """The pixels (H, W) bool within Euclidean distance ``r`` px of ``mask`` (its
    dilation by a disc of radius r): OpenCV's exact distance transform on the mask's
    bounding box grown by r. For the body's wide region (r ~ 50 px) it is ~10 times
    faster than a dilation by so large a structuring element."""
    wide = np.zeros(mask.shape, bool)
    box = grown_box(mask, r)
    if box is None:
        return wide
    d = cv2.distanceTransform((~mask[box]).astype(np.uint8), cv2.DIST_L2,
                              cv2.DIST_MASK_PRECISE)
    wide[box] = d <= r
    return wide


def person_foreground(mask: np.ndarray, core: np.ndarray, wide: np.ndarray) -> np.ndarray:
    """The foreground ``mask`` (H, W) bool cut to the person: its connected components
    (8-connected) that touch ``core``, within ``wide``."""
    n, labels = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    touching = np.zeros(n, bool)
    touching[np.unique(labels[core & mask])] = True
    touching[0] = False                                   # label 0: the background
    return touching[labels] & wide


def neighbour_frames(t: int, n_frames: int, reach: int) -> np.ndarray:
    """Frames t - reach .. t + reach within the video."""
    return np.arange(max(t - reach, 0), min(t + reach + 1, n_frames))
