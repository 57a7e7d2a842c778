"""Per-frame image features for the part likelihoods (paper §4.2) and the 3D tracker (§6).

- :func:`foreground_probability`: background subtraction that tolerates sensor noise,
  a slightly wrong background, global illumination changes and cast shadows, and
  still finds clothes that look like the scene behind them;
- :func:`estimate_background`: the empty scene from the video itself (temporal median)
  when no ``background.png`` is given;
- :func:`canny_edges`: the frame's edges (for the Chamfer term of §6);
- :class:`Features`: everything the likelihoods of :mod:`stages.proposals` read.

Images are BGR uint8, as OpenCV reads them. Pure numpy/OpenCV, no file I/O.
"""
from __future__ import annotations

import inspect
from dataclasses import dataclass, field
from functools import cached_property

import cv2
import numpy as np

#: Probabilities are clipped to [EPS, 1 - EPS] before taking logs, so that a single
#: pixel can cost at most -log(EPS) (a robust, bounded pixel likelihood).
EPS = 0.03
#: The log ratio log p / (1 - p) of a certain background pixel (its lower bound).
LOG_RATIO_MIN = float(np.log(EPS / (1 - EPS)))


# ------------------------------------------------------------------ background
def estimate_background(frames: np.ndarray, max_frames: int = 25,
                        refine: bool = True) -> np.ndarray:
    """The empty scene as the per-pixel temporal median of (a subsample of) the frames.

    With ``refine``, a second median leaves out the pixels that the first background
    calls foreground (so a person who stays long at one place leaks in less); pixels
    that are foreground in every sampled frame keep the plain median.

    Parameters
    ----------
    frames : ndarray of shape (T, H, W, 3), uint8
    max_frames : int
        At most this many frames, evenly spaced, enter the median.
    refine : bool

    Returns
    -------
    ndarray of shape (H, W, 3), uint8
    """
    frames = np.asarray(frames)
    idx = np.unique(np.linspace(0, len(frames) - 1, min(max_frames, len(frames))).round()
                    .astype(int))
    sample = frames[idx]
    bg = np.median(sample, axis=0).astype(np.uint8)
    if not refine or len(sample) < 3:
        return bg
    fg = np.stack([foreground_probability(f, bg) > 0.5 for f in sample])  # (n, H, W)
    masked = np.where(fg[..., None], np.nan, sample.astype(np.float32))
    with np.errstate(all="ignore"):
        import warnings
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            med = np.nanmedian(masked, axis=0)
    med = np.where(np.isfinite(med), med, bg)
    return np.clip(med.round(), 0, 255).astype(np.uint8)


# ------------------------------------------------------------------ foreground
def _plane_sum(planes: list) -> np.ndarray:
    """planes[0] + planes[1] + planes[2] of three (H, W) colour planes (the order of
    additions of an (H, W, 3) image's ``sum(axis=2)``)."""
    out = planes[0] + planes[1]
    out += planes[2]
    return out


def _robust_sigma(x: np.ndarray, floor: float) -> float:
    """1.4826 * MAD of a (mostly background) difference image, at least ``floor``."""
    sub = x[::3, ::3].ravel()
    med = np.median(sub)
    return max(float(1.4826 * np.median(np.abs(sub - med))), floor)


def foreground_probability(frame: np.ndarray, background: np.ndarray,
                           chroma_scale: float = 2.0, bright_scale: float = 4.0,
                           shadow_ratio: float = 0.45, highlight_ratio: float = 1.15,
                           threshold: float = 3.0, softness: float = 1.0,
                           outline_fraction: float = 0.2, outline_window: int = 7,
                           clean: int = 3, support_px: int = 10,
                           support_margin: float = 3.0,
                           support_fraction: float = 0.05) -> np.ndarray:
    """p(foreground) of every pixel by comparing a frame with the empty scene.

    1. Both images are smoothed (sigma 1 px) against sensor noise.
    2. A robust per-frame, per-channel gain ``g_c = median(frame_c / background_c)``
       (most pixels are background) rescales the background: global illumination
       changes and camera gain cancel.
    3. Chromaticity difference ``d_c = |rgb/sum(rgb) - rgb_bg/sum(rgb_bg)|`` weighted by
       brightness (chromaticity of dark pixels is noise); shadows and brightness
       changes leave chromaticity unchanged.
    4. Brightness term on ``rho = log(I / I_bg)``: darkening down to ``shadow_ratio``
       (a cast shadow) and brightening up to ``highlight_ratio`` are free; beyond,
       the excess counts.
    5. Both are divided by their robust (MAD) per-frame spread, so noise and a
       slightly wrong background set their own scale; ``z = d_c/(k_c sigma_c) +
       excess/(k_b sigma_b)``.
    6. An outline pixel mixes the person's colour with the scene's (optics blur, the
       smoothing of step 1), and its z is that fraction of the full contrast: where the
       contrast is strong, a fixed threshold would take in the whole blurred rim. So
       the threshold is ``max(threshold, outline_fraction * z_max)``, z_max the largest
       z within ``outline_window`` px: strong outlines are cut near their middle, and
       the sensitivity that clothes like the background need (a grey trouser on a grey
       floor) does not widen the silhouette elsewhere.
    7. ``p = logistic((z - that threshold) / softness)``, then a small morphological
       opening and closing (``clean`` px) removes speckle and fills pin-holes.
    8. Hysteresis (:func:`_hysteresis`): a small connected region of p > 0.5 (less
       than ``support_fraction`` of the largest one's area) with fewer than
       ``support_px`` pixels of strong evidence (z at least ``support_margin`` above
       its threshold, p > 0.95) keeps only half its p. Sensor noise, compression blocks
       and a textured scene seen slightly differently make such regions; the person's
       region, however camouflaged in parts, is large or connected to strong evidence.

    Parameters
    ----------
    frame, background : ndarray of shape (H, W, 3), uint8 (BGR)
    chroma_scale, bright_scale : float
        How many robust sigmas count as one unit of evidence.
    shadow_ratio, highlight_ratio : float
        Brightness ratios tolerated as shadow / highlight.
    threshold, softness : float
        The logistic's centre and width (in units of z).
    outline_fraction, outline_window : float, int
        The threshold's floor relative to the local contrast, and that neighbourhood's
        size in px (0: a fixed threshold).
    clean : int
        Structuring element size of the clean-up (0: none).
    support_px, support_margin, support_fraction : int, float, float
        The hysteresis: the strong pixels a small region needs (0: no hysteresis), how
        far above the threshold (in units of z) a strong pixel is, and the area
        (relative to the largest region) from which a region stands without them.

    Returns
    -------
    ndarray of shape (H, W), float32 in [0, 1]
    """
    # the colour channels as separate (H, W) planes: numpy's elementwise work on an
    # (H, W, 3) image's short last axis is several times slower
    f = [cv2.GaussianBlur(c, (0, 0), 1.0).astype(np.float32) + 1.0 for c in cv2.split(frame)]
    b = [cv2.GaussianBlur(c, (0, 0), 1.0).astype(np.float32) + 1.0
         for c in cv2.split(background)]
    gain = [np.median(fc[::4, ::4] / bc[::4, ::4]) for fc, bc in zip(f, b)]
    b = [bc * np.clip(g, 0.2, 5.0) for bc, g in zip(b, gain)]
    sf, sb = _plane_sum(f), _plane_sum(b)
    chroma = _plane_sum([np.abs(fc / sf - bc / sb) for fc, bc in zip(f, b)])
    chroma *= np.minimum(sf, sb) / (np.minimum(sf, sb) + 60.0)   # dark -> unreliable
    rho = np.log(sf / sb)
    excess = np.maximum(rho - np.log(highlight_ratio), 0) + \
        np.maximum(np.log(shadow_ratio) - rho, 0)
    sc = _robust_sigma(chroma, 0.004)
    sr = _robust_sigma(rho, 0.01)
    z = chroma / (chroma_scale * sc) + excess / max(bright_scale * sr, 0.05)
    thr = threshold
    if outline_fraction > 0 and outline_window > 1:
        z_max = cv2.dilate(z, np.ones((outline_window, outline_window), np.uint8))
        thr = np.maximum(threshold, outline_fraction * z_max)
    p = 1.0 / (1.0 + np.exp(-(z - thr) / softness))
    p = p.astype(np.float32)
    if clean > 0:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (clean, clean))
        p = cv2.morphologyEx(p, cv2.MORPH_OPEN, k)
        p = cv2.morphologyEx(p, cv2.MORPH_CLOSE, k)
    if support_px > 0:
        p = _hysteresis(p, 1.0 / (1.0 + np.exp(-support_margin / softness)), support_px,
                        support_fraction)
    return np.clip(p, 0.0, 1.0)


def _hysteresis(p: np.ndarray, strong: float, min_strong: int,
                min_fraction: float) -> np.ndarray:
    """p (H, W) with the evidence of small, unsupported foreground halved.

    A connected region of p > 0.5 smaller than ``min_fraction`` of the largest region
    and with fewer than ``min_strong`` pixels of p > ``strong`` is what noise,
    compression blocks and a textured scene make near the threshold; a person's
    region, however camouflaged in parts, is connected to strong evidence somewhere
    (hysteresis thresholding, as Canny's) or is large (a person camouflaged all over).
    Such regions keep half their p (below 0.5: no longer foreground in any mask, and a
    weak vote against the person in the part likelihoods' log ratio).
    """
    n, labels, stats, _ = cv2.connectedComponentsWithStats((p > 0.5).astype(np.uint8),
                                                           connectivity=8)
    if n <= 1:
        return p
    area = stats[:, cv2.CC_STAT_AREA]
    small = area < min_fraction * area[1:].max()
    small[0] = False
    if not small.any():
        return p
    n_strong = np.bincount(labels[p > strong], minlength=n)          # strong pixels only
    weak = small & (n_strong < min_strong)
    if not weak.any():
        return p
    out = p.copy()
    out[weak[labels]] *= 0.5
    return out


def foreground_options() -> dict:
    """The settings :func:`foreground_probability` runs with (its defaults), for the
    artifacts' configs: results made with other settings are not taken as current."""
    params = inspect.signature(foreground_probability).parameters.values()
    return {p.name: p.default for p in params if p.default is not inspect.Parameter.empty}


# ------------------------------------------------------------------ edges
def canny_edges(frame: np.ndarray, low: float | None = None,
                high: float | None = None) -> np.ndarray:
    """The Canny edges of the frame, bool (H, W).

    Thresholds default to 0.66 and 1.33 times the median grey level's gradient
    scale (the usual automatic Canny rule), so contrast changes do not matter.

    Parameters
    ----------
    frame : ndarray of shape (H, W, 3) uint8 or (H, W) uint8

    Returns
    -------
    ndarray of shape (H, W), bool
    """
    grey = frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    grey = cv2.GaussianBlur(grey, (0, 0), 1.0)
    if low is None or high is None:
        gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0)
        gy = cv2.Sobel(grey, cv2.CV_32F, 0, 1)
        magnitude = np.hypot(gx, gy)
        edge = magnitude[magnitude > 0]             # empty only for a flat image
        m = float(np.median(edge)) if edge.size else 50.0
        low, high = max(10.0, 2.0 * m), max(20.0, 4.0 * m)
    return cv2.Canny(grey, low, high) > 0


# ------------------------------------------------------------------ bundle
@dataclass(frozen=True)
class Features:
    """Everything the part likelihoods read about one frame.

    Attributes
    ----------
    fg : ndarray of shape (H, W), float32
        p(foreground) per pixel.
    log_ratio : ndarray of shape (H, W), float32
        ``log p / (1 - p)`` with p clipped to [EPS, 1-EPS]: the bounded per-pixel log
        likelihood ratio of "this pixel belongs to the person" against "to the scene".
    int_ratio : ndarray of shape (H+1, W+1), float64
        Its integral image (cv2.integral), for box sums.
    frame : ndarray of shape (H, W, 3), uint8 or None
        The BGR frame.
    edges : ndarray of shape (H, W), bool
        The frame's Canny edges; computed on first use.
    lab : ndarray of shape (H, W, 3), float32
        The frame in CIE Lab (L 0..100, a and b about -128..127); computed on first use.
    """

    fg: np.ndarray
    log_ratio: np.ndarray
    int_ratio: np.ndarray
    frame: np.ndarray | None = field(default=None, repr=False)

    @cached_property
    def edges(self) -> np.ndarray:
        if self.frame is None:
            return np.zeros(self.fg.shape, bool)
        return canny_edges(self.frame)

    @cached_property
    def lab(self) -> np.ndarray:
        if self.frame is None:
            return np.zeros(self.fg.shape + (3,), np.float32)
        return cv2.cvtColor(self.frame.astype(np.float32) / 255.0, cv2.COLOR_BGR2LAB)

    @property
    def shape(self) -> tuple[int, int]:
        return self.fg.shape


def features_from_fg(fg: np.ndarray, frame: np.ndarray | None = None) -> Features:
    """A :class:`Features` from a foreground probability map (and optionally the frame)."""
    fg = np.asarray(fg, np.float32)
    p = np.clip(fg, EPS, 1 - EPS)
    log_ratio = (np.log(p) - np.log1p(-p)).astype(np.float32)
    return Features(fg=fg, log_ratio=log_ratio, int_ratio=cv2.integral(log_ratio),
                    frame=frame)


def compute_features(frame: np.ndarray, background: np.ndarray, **fg_options) -> Features:
    """:class:`Features` of one BGR frame against the empty-scene background."""
    return features_from_fg(foreground_probability(frame, background, **fg_options), frame)
