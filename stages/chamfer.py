"""The image likelihood of a 3D pose (paper §6): Chamfer distances of the projected
tapered cylinders to the silhouette and to the image edges, occlusion-aware.

For a pose Y the ten tapered cylinders are projected with the calibrated camera into
2D trapezoids (axis endpoints, radii scaled by focal / depth). Three truncated
Chamfer terms, each a mean distance in pixels, read precomputed distance transforms:

- *silhouette*: points spread over the inside of every projected part should lie on
  the foreground; each reads the distance to the nearest foreground pixel;
- *coverage*: a fixed sample of foreground pixels should be explained by the body;
  each reads its distance to the nearest projected part (0 inside one);
- *edges*: points on the two outline sides of each part should lie on image edges
  (those within ``edge_band_px`` of the foreground: the scene's texture and a cast
  shadow's outline are not the person's); an outline point that falls inside a part
  nearer to the camera is occluded and carries no evidence (it is left out of that
  pose's mean).

    log phi(I | Y) = -(w_s D_sil + w_c D_cov + w_e D_edge) / sigma

Nothing here depends on how the video was made: the foreground probability comes
from background subtraction and the edges from Canny on the frame.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from .body.camera import Camera
from .body.skeleton import PART_RADII, forward_kinematics, part_endpoints
from .person_region import dilate_disc, grown_box, person_foreground


@dataclass(frozen=True)
class ChamferConfig:
    """Weights and scales of the Chamfer likelihood."""

    truncate_px: float = 20.0      # distances are clipped here (robust to clutter)
    sigma_px: float = 0.3          # log phi = -cost / sigma (chosen on walker/turn_left0)
    silhouette_weight: float = 1.0
    coverage_weight: float = 2.0   # uncovered silhouette (chosen on the train renders)
    edge_weight: float = 0.5
    fg_threshold: float = 0.5      # p(foreground) above which a pixel is the person's
    coverage_points: int = 200     # foreground pixels sampled for the coverage term
    edge_band_px: int = 3          # only image edges within this distance (px) of the
                                   # foreground count: the person's, not the scene's
                                   # clutter or a shadow's (0: all; chosen on the train
                                   # renders, with capsules and shadows too)
    along: int = 6                 # sample points along each part's axis
    across: int = 3                # interior sample points across each part
    radius_scale: float = 1.0      # the body's radii (skeleton.PART_RADII) times this: the
                                   # person's width (track.fit_width estimates it)
    person_margin: float = 0.3     # > 0: the foreground cut to the person found in 2D (the
                                   # components touching its parts, within this many 2D
                                   # heights of them; stages.person_region; track only;
                                   # chosen on the train renders); 0: all of it


@dataclass(frozen=True)
class ChamferFeatures:
    """The distance maps of one frame.

    Attributes
    ----------
    fg_dist : ndarray of shape (h, w), float32
        Distance (px) to the nearest foreground pixel (0 on the foreground), over the
        window of the image that starts at pixel ``origin``: the foreground and edges'
        bounding box grown by :func:`window_margin` (beyond it every distance is
        truncated, so the window reads as the whole image does; a 640 x 480 frame's
        two maps take 2.4 MB, a person's window about a tenth of that).
    edge_dist : ndarray of shape (h, w), float32
        Distance (px) to the nearest image edge, over the same window.
    fg_points : ndarray of shape (K, 2)
        A sample of foreground pixel positions (x, y) in the image; K may be 0.
    origin : ndarray of shape (2,)
        The window's first pixel (x0, y0) in the image.
    shape : (H, W)
        The image's size (() when not given).
    """

    fg_dist: np.ndarray
    edge_dist: np.ndarray
    fg_points: np.ndarray
    origin: np.ndarray = field(default_factory=lambda: np.zeros(2))
    shape: tuple = ()

    def full(self, which: str, fill: float) -> np.ndarray:
        """The map ``which`` ("fg_dist" or "edge_dist") over the whole image (H, W),
        ``fill`` outside the window (for figures and tests)."""
        window = getattr(self, which)
        out = np.full(self.shape or window.shape, fill, np.float32)
        x0, y0 = self.origin.astype(int)
        out[y0:y0 + window.shape[0], x0:x0 + window.shape[1]] = window
        return out


@dataclass(frozen=True)
class FrameRows:
    """The distance maps of several frames for one batch of poses: the poses of frame
    ``frames[i]`` are the rows ``bounds[i]`` (consecutive) of the batch, so that one
    least-squares batch (:func:`stages.fit2d.refine_to_image`) fits the candidates of
    several frames; every read of a map is the frame's own (:func:`read_map`).

    Attributes
    ----------
    frames : tuple of ChamferFeatures, each with the same number K of ``fg_points``
    bounds : tuple of slice, the rows of each frame
    fg_points : ndarray of shape (N, K, 2), each row's frame's foreground samples
    """

    frames: tuple
    bounds: tuple
    fg_points: np.ndarray


def frame_rows(frames: list, counts: list) -> FrameRows:
    """:class:`FrameRows` of ``counts[i]`` poses against ``frames[i]`` (their
    ``fg_points`` must be equally many)."""
    if len({len(f.fg_points) for f in frames}) > 1:
        raise ValueError("frame_rows: the frames have different numbers of foreground samples")
    ends = np.cumsum([0] + list(counts))
    pts = np.concatenate([np.broadcast_to(f.fg_points.astype(float), (c,) + f.fg_points.shape)
                          for f, c in zip(frames, counts)])
    return FrameRows(tuple(frames), tuple(slice(a, b) for a, b in zip(ends[:-1], ends[1:])),
                     pts.reshape(int(ends[-1]), -1, 2))


def read_map(feats, which: str, reader, pts: np.ndarray, *args) -> np.ndarray:
    """``reader(map, pts, *args, origin)`` of the map ``which`` ("fg_dist" or
    "edge_dist") at points (N, ..., 2): of one frame (ChamferFeatures), or of each
    row's own frame (:class:`FrameRows`)."""
    if isinstance(feats, ChamferFeatures):
        return reader(getattr(feats, which), pts, *args, feats.origin)
    parts = [reader(getattr(f, which), pts[rows], *args, f.origin)
             for f, rows in zip(feats.frames, feats.bounds)]
    return np.concatenate(parts) if len(parts) > 1 else parts[0]


def window_margin(truncate_px: float) -> int:
    """How far (px) beyond the foreground and edges the distance maps must reach: any
    pixel farther has a distance above ``truncate_px`` (OpenCV's 3 x 3 DIST_L2 is at
    least 0.955 of the Euclidean distance), read as the truncation anyway, and a
    bilinear read needs one more pixel."""
    return int(np.ceil(truncate_px / 0.95)) + 2


def distance_to(pixels: np.ndarray, fill: float) -> np.ndarray:
    """Distance (px, float32 (H, W)) of every pixel to the nearest of ``pixels`` (bool
    (H, W); OpenCV's 3 x 3 DIST_L2); ``fill`` everywhere when there is none."""
    if not pixels.any():
        return np.full(pixels.shape, fill, np.float32)
    return cv2.distanceTransform((~pixels).astype(np.uint8), cv2.DIST_L2, 3)


def person_edges(edges: np.ndarray, mask: np.ndarray, band_px: int) -> np.ndarray:
    """The image edges (bool (H, W)) within ``band_px`` of the foreground ``mask``: the
    person's outline and the edges inside it, not the scene's clutter or a shadow's
    (all of them with ``band_px`` 0 or an empty mask)."""
    edges = np.asarray(edges, bool)
    if band_px > 0 and mask.any():
        edges = edges & dilate_disc(mask, band_px)
    return edges


def chamfer_features(fg: np.ndarray, edges: np.ndarray, config: ChamferConfig,
                     rng: np.random.Generator,
                     region: tuple[np.ndarray, np.ndarray] | None = None) -> ChamferFeatures:
    """Distance maps of one frame from its foreground probability and edge map.

    Parameters
    ----------
    fg : ndarray of shape (H, W)
        p(foreground) per pixel.
    edges : ndarray of shape (H, W), bool
        The frame's Canny edges (:func:`stages.features.canny_edges`); those farther than
        ``config.edge_band_px`` from the foreground are left out.
    region : (core, wide), bool arrays of shape (H, W), optional
        The person's 2D body (:func:`stages.person_region.body_regions`): the foreground
        is cut to the components touching ``core``, within ``wide``
        (:func:`stages.person_region.person_foreground`).
    """
    mask = (np.asarray(fg) > config.fg_threshold)
    if region is not None:
        mask = person_foreground(mask, *region)
    edges = person_edges(edges, mask, config.edge_band_px)
    ys, xs = np.nonzero(mask)
    k = min(config.coverage_points, len(xs))
    pick = rng.choice(len(xs), size=k, replace=False) if k else np.zeros(0, int)
    pts = np.stack([xs[pick], ys[pick]], axis=-1).astype(float)   # pixel centres (OpenCV)
    # the maps' window (one pixel at the origin when there is neither foreground nor edge),
    # and the distance transforms of the window alone (~0.2 ms each at 640 x 480 against
    # ~3 ms for the frame): every foreground and edge pixel is in it, and the shortest
    # 3 x 3 chamfer path between two of its pixels stays within their bounding box, so
    # the distances are the whole frame's (to float rounding, ~1e-5 px: OpenCV's two
    # passes add up in another order)
    rows, cols = grown_box(mask | edges, window_margin(config.truncate_px)) or \
        (slice(0, 1), slice(0, 1))
    return ChamferFeatures(distance_to(mask[rows, cols], config.truncate_px),
                           distance_to(edges[rows, cols], config.truncate_px), pts,
                           np.array([cols.start, rows.start], float), mask.shape)


# ------------------------------------------------------------------ projection
def projected_parts(Y: np.ndarray, camera: Camera, points: np.ndarray | None = None,
                    radius_scale: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ten tapered cylinders of poses Y in the image.

    Parameters
    ----------
    Y : ndarray of shape (N, 47)
    points : ndarray of shape (N, 16, 3), optional
        Y's forward-kinematics points, when the caller has them already.
    radius_scale : float
        The body's radii (:data:`stages.body.skeleton.PART_RADII`) times this.

    Returns
    -------
    ends : ndarray of shape (N, 10, 2, 2)
        Projected proximal and distal axis points (px).
    radii : ndarray of shape (N, 10, 2)
        Projected radii at the two ends (px): r * fy / z.
    depth : ndarray of shape (N, 10)
        Camera depth of each axis midpoint (m); NaN-free only in front of the camera.
    """
    if points is None:
        points = forward_kinematics(Y).points
    ends3d = part_endpoints(points)                                    # (N, P, 2, 3)
    pc = camera.to_camera(ends3d)                                      # once for both
    z = pc[..., 2]                                                     # (N, P, 2)
    ends = camera.project_camera(pc)
    radii = radius_scale * PART_RADII[None] * camera.K[1, 1] / np.maximum(z, 1e-3)
    return ends, radii, z.mean(axis=-1)


def part_points(ends: np.ndarray, radii: np.ndarray, along: int, offsets: np.ndarray
                ) -> np.ndarray:
    """Points a + t (b - a) + s r(t) n over each trapezoid.

    Parameters
    ----------
    ends : ndarray of shape (N, P, 2, 2)
    radii : ndarray of shape (N, P, 2)
    along : int
        Values of t, evenly spaced in (0, 1).
    offsets : ndarray of shape (S,)
        Values of s (fractions of the local radius across the axis).

    Returns
    -------
    ndarray of shape (N, P, along * S, 2)
    """
    t = (np.arange(along) + 0.5) / along                               # (A,)
    # x and y apart (numpy is slow on a last axis of length 2), stacked at the end
    ax, ay = ends[..., 0, 0], ends[..., 0, 1]                          # a (N, P)
    dx, dy = ends[..., 1, 0] - ax, ends[..., 1, 1] - ay                # d = b - a
    norm = np.maximum(np.sqrt(dy * dy + dx * dx), 1e-9)
    nx, ny = -dy / norm, dx / norm                                     # unit normal
    r = radii[..., 0, None] + t * (radii[..., 1, None] - radii[..., 0, None])   # (N, P, A)
    across = r[..., None] * offsets                                    # (N, P, A, S)
    px = (ax[..., None] + t * dx[..., None])[..., None] + across * nx[..., None, None]
    py = (ay[..., None] + t * dy[..., None])[..., None] + across * ny[..., None, None]
    return np.stack([px, py], axis=-1).reshape(*ends.shape[:2], -1, 2)


def segment_distance(points: np.ndarray, ends: np.ndarray, radii: np.ndarray
                     ) -> np.ndarray:
    """Signed distance of points to each trapezoid (negative inside).

    Parameters
    ----------
    points : ndarray of shape (N, K, 2)
    ends : ndarray of shape (N, P, 2, 2)
    radii : ndarray of shape (N, P, 2)

    Returns
    -------
    ndarray of shape (N, K, P): |q - closest axis point| - r(t).
    """
    # x and y apart (reductions over a last axis of length 2 are slow in numpy), and
    # in place on the (N, K, P) arrays (two of them besides the result)
    ax, ay = ends[:, None, :, 0, 0], ends[:, None, :, 0, 1]            # (N, 1, P)
    dx, dy = ends[:, None, :, 1, 0] - ax, ends[:, None, :, 1, 1] - ay
    qx, qy = points[:, :, None, 0] - ax, points[:, :, None, 1] - ay    # (N, K, P)
    t = qx * dx                                                        # t = q.d / |d|^2
    w = qy * dy
    t += w
    t /= np.maximum(dx * dx + dy * dy, 1e-9)
    np.clip(t, 0, 1, out=t)
    qx -= np.multiply(t, dx, out=w)                                    # q - closest
    qy -= np.multiply(t, dy, out=w)
    np.multiply(qx, qx, out=qx)
    np.multiply(qy, qy, out=qy)
    qx += qy
    np.sqrt(qx, out=qx)
    r0 = radii[:, None, :, 0]
    t *= radii[:, None, :, 1] - r0                                     # r(t) = r0 + t (r1 - r0)
    t += r0
    qx -= t                                                            # - r(t)
    return qx


def _lookup(image: np.ndarray, pts: np.ndarray, outside: float,
            origin: np.ndarray | None = None) -> np.ndarray:
    """Nearest-pixel values of ``image`` at points (..., 2) (pixel i centred at i, as
    :meth:`stages.body.camera.Camera.project`); ``outside`` off the image. ``origin``
    (x0, y0): the image pixel where ``image`` starts (a window of the frame,
    :class:`ChamferFeatures`); the points are in the frame's pixels."""
    H, W = image.shape
    x, y = np.floor(pts[..., 0] + 0.5), np.floor(pts[..., 1] + 0.5)
    if origin is not None and origin.any():
        x -= origin[0]                                    # whole pixels: exact
        y -= origin[1]
    ok = (x >= 0) & (x < W) & (y >= 0) & (y < H)                      # False for NaN
    x, y = np.where(ok, x, 0).astype(np.intp), np.where(ok, y, 0).astype(np.intp)
    out = image[y, x].astype(np.float64)
    out[~ok] = outside
    return out


#: A part hides another's outline point only when it is this much nearer (m).
OCCLUSION_MARGIN_M = 0.02


def outline_visibility(points: np.ndarray, ends: np.ndarray, radii: np.ndarray,
                       depth: np.ndarray, margin_m: float = OCCLUSION_MARGIN_M) -> np.ndarray:
    """Which outline points are not hidden by a part nearer to the camera.

    Parameters
    ----------
    points : ndarray of shape (N, P * K, 2)
        K outline points per part, part by part.
    ends, radii : the projected parts, (N, P, 2, 2) and (N, P, 2)
    depth : ndarray of shape (N, P)
        Camera depth of each part.

    Returns
    -------
    ndarray of shape (N, P * K), bool
    """
    P = ends.shape[1]
    K = points.shape[1] // P
    owner = np.repeat(np.arange(P), K)                                     # (PK,)
    return ~occluded(points, depth[:, owner], ends, radii, depth, owner, margin_m, K)


def occluded(points: np.ndarray, owner_depth: np.ndarray, ends: np.ndarray,
             radii: np.ndarray, depth: np.ndarray, own: np.ndarray | None = None,
             margin_m: float = OCCLUSION_MARGIN_M, group: int = 1) -> np.ndarray:
    """Whether outline points fall inside a part nearer to the camera than their own.

    The points come in runs of ``group`` from one part each (one owner and one owner
    depth per run, as a part's outline points), and only the (pose, run, occluder)
    triples that can hide a point are measured: the occluder nearer than the run's
    part, not its own, and its trapezoid's bounding box (the axis's, grown by the larger
    radius: a point inside is within r(t) - 0.5 px of the axis) overlapping the run's
    points' box (of its finite points: a NaN point is inside nothing). The answer is
    that of every point against every occluder, for a fraction of the work.

    Parameters
    ----------
    points : ndarray of shape (N or 1, Q, 2)
    owner_depth : ndarray of shape (N or 1, Q)
        Camera depth of each point's own part.
    ends, radii, depth : the candidate occluders, (N or 1, p, 2, 2), (N or 1, p, 2)
        and (N or 1, p)
    own : ndarray of shape (Q,), optional
        Each point's own part among those p (never its occluder).
    group : int
        The length of the points' runs (Q a multiple of it).

    Returns
    -------
    ndarray of shape (N, Q), bool
    """
    N = np.broadcast_shapes(points.shape[:1], ends.shape[:1], owner_depth.shape[:1],
                            depth.shape[:1])[0]
    Q, p = points.shape[1], ends.shape[1]
    if Q % group:
        raise ValueError(f"{Q} points do not come in runs of {group}")
    G = Q // group
    pts = np.broadcast_to(points, (N, Q, 2)).reshape(N, G, group, 2)
    run_depth = np.broadcast_to(owner_depth, (N, Q)).reshape(N, G, group)[:, :, 0]
    ends, radii = np.broadcast_to(ends, (N, p, 2, 2)), np.broadcast_to(radii, (N, p, 2))
    # the boxes x and y apart (numpy reduces slowly over short axes); NaN meets nothing
    grow = np.maximum(radii[..., 0], radii[..., 1])[:, None]               # (N, 1, p)
    meet = np.broadcast_to(depth, (N, p))[:, None, :] < run_depth[..., None] - margin_m
    for c in (0, 1):
        a, b = ends[:, None, :, 0, c], ends[:, None, :, 1, c]              # (N, 1, p)
        run = pts[..., c]                                                  # (N, G, group)
        meet &= np.fmin.reduce(run, axis=-1)[..., None] <= np.maximum(a, b) + grow
        meet &= np.fmax.reduce(run, axis=-1)[..., None] >= np.minimum(a, b) - grow
    if own is not None:
        meet[:, np.arange(G), np.asarray(own)[::group]] = False
    n, g, j = np.nonzero(meet)                          # sorted by (n, g): runs contiguous
    hidden = np.zeros((N * G, group), bool)
    if len(n):
        inside = segment_distance(pts[n, g], ends[n, j][:, None],
                                  radii[n, j][:, None])[..., 0] < -0.5     # (L, group)
        run = n * G + g
        first = np.flatnonzero(np.r_[True, run[1:] != run[:-1]])
        hidden[run[first]] = np.logical_or.reduceat(inside, first, axis=0)
    return hidden.reshape(N, Q)


def _bilinear_corners(image: np.ndarray, pts: np.ndarray, origin: np.ndarray | None = None):
    """What bilinear reads of ``image`` at points (..., 2) need: which points are on the
    image, their fractional offsets fx, fy and the four neighbouring pixel values
    (``origin`` as for :func:`_lookup`; whole pixels, so the offsets are exact)."""
    if origin is not None and origin.any():
        pts = pts - origin
    H, W = image.shape
    x = np.nan_to_num(pts[..., 0], nan=-10.0)
    y = np.nan_to_num(pts[..., 1], nan=-10.0)
    ok = (x >= 0) & (x <= W - 1) & (y >= 0) & (y <= H - 1)
    x, y = np.clip(x, 0, W - 1.001), np.clip(y, 0, H - 1.001)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    return (ok, x - x0, y - y0, image[y0, x0], image[y0, x0 + 1], image[y0 + 1, x0],
            image[y0 + 1, x0 + 1])


def _bilinear(image: np.ndarray, pts: np.ndarray, outside: float,
              origin: np.ndarray | None = None) -> np.ndarray:
    """Bilinear values of ``image`` at points (..., 2) (pixel i centred at i), so the
    residuals of :func:`chamfer_residuals` are smooth in the pose; ``outside`` off the
    image; ``origin`` as for :func:`_lookup`."""
    ok, fx, fy, v00, v10, v01, v11 = _bilinear_corners(image, pts, origin)
    v = (v00 * (1 - fx) * (1 - fy) + v10 * fx * (1 - fy)
         + v01 * (1 - fx) * fy + v11 * fx * fy)
    return np.where(ok, v, outside)


def _bilinear_gradient(image: np.ndarray, pts: np.ndarray,
                       origin: np.ndarray | None = None) -> np.ndarray:
    """The gradient (..., 2) of :func:`_bilinear` in (x, y) at points (..., 2); 0 off
    the image (where it reads a constant); ``origin`` as for :func:`_lookup`."""
    ok, fx, fy, v00, v10, v01, v11 = _bilinear_corners(image, pts, origin)
    gx = (v10 - v00) * (1 - fy) + (v11 - v01) * fy
    gy = (v01 - v00) * (1 - fx) + (v11 - v10) * fx
    return np.where(ok[..., None], np.stack([gx, gy], axis=-1), 0.0)


@dataclass
class PointDistances:
    """The truncated distances (px) of one batch of poses' sample points.

    Attributes
    ----------
    silhouette : ndarray of shape (N, Ki)   interior points to the foreground
    edge : ndarray of shape (N, Ko)         outline points to image edges
    visible : ndarray of shape (N, Ko)      outline points not hidden by a nearer part
    coverage : ndarray of shape (N, K)      foreground samples to the body (K may be 0)
    coverage_part : ndarray of shape (N, K) the part nearest to each foreground sample
                                            (None unless asked for)
    bad : ndarray of shape (N,)             poses with a part behind the camera
    points : ndarray of shape (N, P, A, S, 2) the sample points of every part: A along
                                            its axis, S = :func:`sample_offsets` across
    """

    silhouette: np.ndarray
    edge: np.ndarray
    visible: np.ndarray
    coverage: np.ndarray
    coverage_part: np.ndarray | None
    bad: np.ndarray
    points: np.ndarray

    def where(self, mask: np.ndarray, other: "PointDistances") -> "PointDistances":
        """This batch's rows where ``mask`` (N,) is True, ``other``'s elsewhere."""
        def pick(a, b):
            m = mask.reshape(-1, *([1] * (a.ndim - 1)))
            return np.where(m, a, b)
        part = (None if self.coverage_part is None or other.coverage_part is None
                else pick(self.coverage_part, other.coverage_part))
        return PointDistances(pick(self.silhouette, other.silhouette),
                              pick(self.edge, other.edge), pick(self.visible, other.visible),
                              pick(self.coverage, other.coverage), part,
                              pick(self.bad, other.bad), pick(self.points, other.points))


def sample_offsets(config: ChamferConfig) -> np.ndarray:
    """The sample points' offsets across each part, in units of its local radius:
    ``config.across`` interior points over -0.6 .. 0.6, then the two outline points
    -1 and +1. Shape (across + 2,)."""
    return np.concatenate([np.linspace(-0.6, 0.6, config.across), [-1.0, 1.0]])


def sample_points(ends: np.ndarray, radii: np.ndarray, config: ChamferConfig
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The sample points of parts (N, p, 2, 2), in one pass over their axes: all of
    them (N, p, A, S, 2), the interior ones (N, p A S_in, 2) and the outline ones
    (N, p A 2, 2), part by part (S = :func:`sample_offsets`, S_in = ``config.across``)."""
    offsets = sample_offsets(config)
    N, p = ends.shape[:2]
    samples = part_points(ends, radii, config.along, offsets).reshape(N, p, config.along,
                                                                      len(offsets), 2)
    return (samples, samples[..., :config.across, :].reshape(N, -1, 2),
            samples[..., config.across:, :].reshape(N, -1, 2))


def point_distances(Y: np.ndarray, camera: Camera, feats: ChamferFeatures | FrameRows,
                    config: ChamferConfig, lookup=_lookup,
                    points: np.ndarray | None = None, dtype=np.float64,
                    nearest: bool = False) -> PointDistances:
    """Every sample point's truncated distance for poses Y (N, 47); ``lookup(map,
    points, outside, origin)`` reads the distance maps (nearest pixel, or
    :func:`_bilinear` for smooth residuals);
    ``points``: Y's forward-kinematics points, if at hand; ``dtype``, ``nearest``: as
    for :func:`part_distances`."""
    ends, radii, depth = projected_parts(np.atleast_2d(Y), camera, points,
                                         config.radius_scale)
    return part_distances(ends, radii, feats, config, lookup, depth=depth, dtype=dtype,
                          nearest=nearest)


def part_distances(ends: np.ndarray, radii: np.ndarray, feats: ChamferFeatures | FrameRows,
                   config: ChamferConfig, lookup=_lookup, depth: np.ndarray | None = None,
                   visible: np.ndarray | None = None,
                   coverage_part: np.ndarray | None = None, nearest: bool = False,
                   dtype=np.float64) -> PointDistances:
    """Every sample point's truncated distance for projected parts.

    Parameters
    ----------
    ends : ndarray of shape (N, P, 2, 2)
    radii : ndarray of shape (N, P, 2)
    depth : ndarray of shape (N, P), optional
        Camera depth of each part, for the outline points' visibility.
    visible : ndarray of shape (N, P * 2 * along), bool, optional
        The outline points' visibility, given instead of ``depth`` (held fixed while
        the parts move, as for derivatives).
    coverage_part : ndarray of shape (N, K), int, optional
        The part nearest to each foreground sample, held fixed likewise: the samples'
        distances are measured to these parts only.
    nearest : bool
        Find each foreground sample's nearest part (``coverage_part``).
    dtype : numpy dtype
        Of the point-to-part distances (float32: half the time, ~1e-4 px).
    """
    tau = config.truncate_px
    N = ends.shape[0]
    samples, inner, outline = sample_points(ends, radii, config)
    ends_d, radii_d = ends.astype(dtype, copy=False), radii.astype(dtype, copy=False)
    if visible is None:
        visible = outline_visibility(outline.astype(dtype, copy=False), ends_d, radii_d, depth)
    K = feats.fg_points.shape[-2]
    if K and coverage_part is None:
        pts = np.broadcast_to(feats.fg_points.astype(dtype, copy=False), (N, K, 2))
        dist = segment_distance(pts, ends_d, radii_d)                      # (N, K, P)
        coverage_part = dist.argmin(axis=-1) if nearest else None
        cov = np.minimum(np.maximum(dist.min(axis=-1), 0), tau).astype(float)
    elif K:
        rows = np.arange(N)[:, None]
        one = segment_distance(np.broadcast_to(feats.fg_points, (N, K, 2)).reshape(-1, 1, 2),
                               ends[rows, coverage_part].reshape(-1, 1, 2, 2),
                               radii[rows, coverage_part].reshape(-1, 1, 2))  # (N K, 1, 1)
        cov = np.minimum(np.maximum(one.reshape(N, K), 0), tau)
    else:
        cov, coverage_part = np.zeros((N, 0)), np.zeros((N, 0), int)
    return PointDistances(
        silhouette=np.minimum(read_map(feats, "fg_dist", lookup, inner, tau), tau),
        edge=np.minimum(read_map(feats, "edge_dist", lookup, outline, tau), tau),
        visible=visible, coverage=cov, coverage_part=coverage_part,
        bad=~np.all(np.isfinite(ends), axis=(1, 2, 3)), points=samples)


def _weighted_residuals(d: PointDistances, config: ChamferConfig) -> np.ndarray:
    """The residual vector (N, R) of :func:`chamfer_residuals` from the distances."""
    parts = [d.silhouette * np.sqrt(config.silhouette_weight / d.silhouette.shape[1]),
             d.edge * d.visible * np.sqrt(config.edge_weight / d.edge.shape[1])]
    if d.coverage.shape[1]:
        parts.append(d.coverage * np.sqrt(config.coverage_weight / d.coverage.shape[1]))
    return np.where(d.bad[:, None], config.truncate_px, np.concatenate(parts, axis=1))


def residual_distances(Y: np.ndarray, camera: Camera, feats: ChamferFeatures | FrameRows,
                       config: ChamferConfig = ChamferConfig(),
                       points: np.ndarray | None = None) -> PointDistances:
    """The distances behind :func:`chamfer_residuals` and :func:`chamfer_jacobian` of
    poses Y (N, 47): bilinear reads, each foreground sample's nearest part found."""
    return point_distances(Y, camera, feats, config, _bilinear, points, nearest=True)


def chamfer_residuals(Y: np.ndarray, camera: Camera, feats: ChamferFeatures | FrameRows,
                      config: ChamferConfig = ChamferConfig(),
                      points: np.ndarray | None = None,
                      distances: PointDistances | None = None) -> np.ndarray:
    """The Chamfer terms as one residual vector per pose, for least-squares refinement.

    Every sample point's truncated distance (bilinear, so smooth in Y), each term's
    points scaled by sqrt(weight / count) so that the squared residuals weigh the three
    terms as :func:`log_likelihood` does; occluded outline points get 0.
    ``distances``: Y's :func:`residual_distances`, if at hand.

    Returns
    -------
    ndarray of shape (N, R), pixels
    """
    if distances is None:
        distances = residual_distances(Y, camera, feats, config, points)
    return _weighted_residuals(distances, config)


def _sample_point_derivatives(grad: np.ndarray, ends: np.ndarray, radii: np.ndarray,
                              along: int, offsets: np.ndarray) -> np.ndarray:
    """g^T dp / d theta for the sample points p of :func:`part_points` and map gradients
    g at them, theta = (a, b, r_a, r_b) of the point's part.

    With d = b - a, u = d / |d|, n = R u (R the quarter turn), r(t) = r_a + t (r_b - r_a)
    and p = a + t d + s r(t) n:

        dp/da = (1 - t) I - s r(t) dn/dd,   dp/db = t I + s r(t) dn/dd,
        dn/dd = R (I - u u^T) / |d|,
        dp/dr_a = s (1 - t) n,              dp/dr_b = s t n.

    Parameters
    ----------
    grad : ndarray of shape (N, P, A, S, 2)
        The map's gradient at each point (A = ``along`` values of t, S = ``offsets``).
    ends : ndarray of shape (N, P, 2, 2)
    radii : ndarray of shape (N, P, 2)

    Returns
    -------
    ndarray of shape (N, P, A, S, 6)
    """
    t = ((np.arange(along) + 0.5) / along)[:, None]                   # (A, 1)
    d = ends[..., 1, :] - ends[..., 0, :]                              # (N, P, 2)
    L = np.maximum(np.linalg.norm(d, axis=-1), 1e-9)                  # (N, P)
    ux, uy = (d[..., 0] / L)[..., None, None], (d[..., 1] / L)[..., None, None]
    length = L[..., None, None]
    gx, gy = grad[..., 0], grad[..., 1]                                # (N, P, A, S)
    vu = gy * ux - gx * uy                                             # v.u, v = g^T R
    gnx, gny = (gy - vu * ux) / length, (-gx - vu * uy) / length      # g^T dn/dd
    r = radii[..., 0, None] + t[:, 0] * (radii[..., 1, None] - radii[..., 0, None])
    sr = r[..., None] * offsets                                        # (N, P, A, S)
    g_n = gx * -uy + gy * ux                                           # g . n
    return np.stack([(1 - t) * gx - sr * gnx, (1 - t) * gy - sr * gny,
                     t * gx + sr * gnx, t * gy + sr * gny,
                     offsets * (1 - t) * g_n, offsets * t * g_n], axis=-1)


def _coverage_derivatives(q: np.ndarray, ends: np.ndarray, radii: np.ndarray,
                          active: np.ndarray) -> np.ndarray:
    """d/d theta of a foreground sample's truncated distance min(max(D, 0), tau) to its
    part, D = |q - a - t* d| - r(t*) with t* = clip((q - a).d / d.d, 0, 1).

    With w = q - a - t* d and e = w / |w|: at fixed t, dD/da = -(1 - t) e, dD/db = -t e,
    dD/dr_a = -(1 - t), dD/dr_b = -t; t* moves too (inside (0, 1) only), and since
    e.d = 0 there, dD/dt* = -(r_b - r_a), with

        dt*/da = (2 t d - d - (q - a)) / d.d,   dt*/db = ((q - a) - 2 t d) / d.d.

    Parameters
    ----------
    q : ndarray of shape (N, K, 2)        the samples
    ends : ndarray of shape (N, K, 2, 2)  each sample's part
    radii : ndarray of shape (N, K, 2)
    active : ndarray of shape (N, K), bool
        Where the truncated distance is neither 0 (inside) nor truncated.

    Returns
    -------
    ndarray of shape (N, K, 6); 0 where not ``active``
    """
    a, d = ends[..., 0, :], ends[..., 1, :] - ends[..., 0, :]
    dd = np.maximum(np.sum(d * d, axis=-1), 1e-9)[..., None]          # (N, K, 1)
    qa = q - a
    t_raw = np.sum(qa * d, axis=-1, keepdims=True) / dd
    t = np.clip(t_raw, 0, 1)
    w = qa - t * d
    rho = np.linalg.norm(w, axis=-1, keepdims=True)
    e = w / np.maximum(rho, 1e-12)
    ra, rb = radii[..., :1], radii[..., 1:]
    c = np.where((t_raw > 0) & (t_raw < 1), ra - rb, 0.0)             # dD/dt*
    out = np.concatenate([-(1 - t) * e + c * (2 * t * d - d - qa) / dd,
                          -t * e + c * (qa - 2 * t * d) / dd, -(1 - t), -t], axis=-1)
    return np.where(active[..., None], out, 0.0)


def chamfer_jacobian(Y: np.ndarray, Y_steps: np.ndarray, eps: float, camera: Camera,
                     feats: ChamferFeatures | FrameRows,
                     config: ChamferConfig = ChamferConfig(),
                     points: np.ndarray | None = None,
                     points_steps: np.ndarray | None = None,
                     distances: PointDistances | None = None) -> np.ndarray:
    """The Jacobian of :func:`chamfer_residuals` by the chain rule through the parts.

    A residual depends on the pose only through one projected part, theta_p = (a, b,
    r_a, r_b) (6 numbers): its own part for the silhouette and edge points, the nearest
    part for a foreground sample. So

        dr / d delta_j = sum_k  (dr / d theta_{p(r),k}) (d theta_{p(r),k} / d delta_j)

    with the first factor analytic (the distance maps' bilinear gradients through the
    sample points, :func:`_sample_point_derivatives`; the foreground samples' distances,
    :func:`_coverage_derivatives`; the visibility of the outline and the part nearest
    to each foreground sample held fixed) and the second by forward differences of the
    projection alone.

    Parameters
    ----------
    Y : ndarray of shape (N, 47)
        The poses at which to linearise.
    Y_steps : ndarray of shape (N, D, 47)
        Y moved by ``eps`` along each of D tangent directions.
    eps : float
        The size of those steps.
    points, points_steps : ndarray of shape (N, 16, 3) and (N D, 16, 3), optional
        The forward-kinematics points of Y and of Y_steps, if at hand.
    distances : PointDistances, optional
        Y's :func:`residual_distances`, if at hand (the fit scored Y already).

    Returns
    -------
    ndarray of shape (N, D, R): the derivative of each residual along each direction.
    """
    N, D = Y_steps.shape[:2]
    ends, radii, depth = projected_parts(Y, camera, points, config.radius_scale)
    P = ends.shape[1]
    d0 = distances if distances is not None else part_distances(
        ends, radii, feats, config, _bilinear, depth=depth, nearest=True)
    theta = np.concatenate([ends.reshape(N, P, 4), radii], axis=-1)            # (N, P, 6)
    ends_s, radii_s, _ = projected_parts(Y_steps.reshape(N * D, -1), camera, points_steps,
                                         config.radius_scale)
    theta_s = np.concatenate([ends_s.reshape(N, D, P, 4), radii_s.reshape(N, D, P, 2)],
                             axis=-1)
    dtheta = (theta_s - theta[:, None]) / eps                                  # (N, D, P, 6)
    # dr / d theta of each residual, in the order of _weighted_residuals
    tau, S_in, pts = config.truncate_px, config.across, d0.points
    grad = np.concatenate([read_map(feats, "fg_dist", _bilinear_gradient, pts[..., :S_in, :]),
                           read_map(feats, "edge_dist", _bilinear_gradient, pts[..., S_in:, :])],
                          axis=3)
    dp = _sample_point_derivatives(grad, ends, radii, config.along,
                                   sample_offsets(config))                      # (N,P,A,S,6)
    sil = dp[..., :S_in, :].reshape(N, -1, 6) * (
        (d0.silhouette < tau) * np.sqrt(config.silhouette_weight / d0.silhouette.shape[1])
    )[..., None]
    edge = dp[..., S_in:, :].reshape(N, -1, 6) * (
        (d0.edge < tau) * d0.visible * np.sqrt(config.edge_weight / d0.edge.shape[1])
    )[..., None]
    dr = [sil, edge]
    K = d0.coverage.shape[1]
    if K:
        rows = np.arange(N)[:, None]
        q = np.broadcast_to(feats.fg_points, (N, K, 2))
        dr.append(_coverage_derivatives(q, ends[rows, d0.coverage_part],
                                        radii[rows, d0.coverage_part],
                                        (d0.coverage > 0) & (d0.coverage < tau))
                  * np.sqrt(config.coverage_weight / K))
    dr = np.concatenate(dr, axis=1)                                            # (N, R, 6)
    n_in = d0.silhouette.shape[1] // P
    n_out = d0.edge.shape[1] // P
    owner = np.concatenate([np.broadcast_to(np.repeat(np.arange(P), n_in), (N, P * n_in)),
                            np.broadcast_to(np.repeat(np.arange(P), n_out), (N, P * n_out)),
                            d0.coverage_part], axis=1)                         # (N, R)
    # dr / d theta as a sparse (N, P, 6, R) (each residual has one owning part), so
    # that the sum over (p, k) is one batched matrix product
    R = owner.shape[1]
    by_part = np.zeros((N, P, 6, R))
    by_part[np.arange(N)[:, None], owner, :, np.arange(R)[None]] = dr
    J = np.nan_to_num(dtheta).reshape(N, D, P * 6) @ by_part.reshape(N, P * 6, R)
    return np.where(d0.bad[:, None, None] | ~np.isfinite(J), 0.0, J)


# ------------------------------------------------------------------ likelihood
def chamfer_costs(Y: np.ndarray, camera: Camera, feats: ChamferFeatures,
                  config: ChamferConfig = ChamferConfig(),
                  points: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The three truncated Chamfer terms (px) of poses Y against one frame: the mean
    distance of the interior points to the foreground, of the foreground samples to
    the body, and of the visible outline points to image edges (nearest-pixel reads,
    the point-to-part distances in float32).

    Parameters
    ----------
    Y : ndarray of shape (N, 47)
    points : ndarray of shape (N, 16, 3), optional
        Y's forward-kinematics points, if at hand.

    Returns
    -------
    dict with ``silhouette``, ``coverage``, ``edge``, each of shape (N,)
    """
    d = point_distances(Y, camera, feats, config, points=points, dtype=np.float32)
    N = len(d.bad)
    costs = {"silhouette": d.silhouette.mean(axis=1),
             "coverage": d.coverage.mean(axis=1) if d.coverage.shape[1] else np.zeros(N),
             "edge": edge_term(d)}
    return {k: np.where(d.bad, config.truncate_px, v) for k, v in costs.items()}


def edge_term(d: PointDistances) -> np.ndarray:
    """D_edge (N,): the mean distance (px) of the visible outline points to image edges
    (occluded ones left out of each pose's mean)."""
    return np.sum(d.edge * d.visible, axis=1) / np.maximum(d.visible.sum(axis=1), 1)


def weighted_cost(Y: np.ndarray, camera: Camera, feats: ChamferFeatures,
                  config: ChamferConfig = ChamferConfig(),
                  points: np.ndarray | None = None) -> np.ndarray:
    """w_s D_sil + w_c D_cov + w_e D_edge (px), shape (N,), of poses Y (N, 47)."""
    return weigh_costs(chamfer_costs(Y, camera, feats, config, points), config)


def weigh_costs(costs: dict[str, np.ndarray], config: ChamferConfig) -> np.ndarray:
    """w_s D_sil + w_c D_cov + w_e D_edge (px) of the terms of :func:`chamfer_costs`."""
    return (config.silhouette_weight * costs["silhouette"] + config.coverage_weight *
            costs["coverage"] + config.edge_weight * costs["edge"])


def mean_distance(Y: np.ndarray, camera: Camera, feats: ChamferFeatures,
                  config: ChamferConfig = ChamferConfig()) -> np.ndarray:
    """How far, on average, poses Y (N, 47) are from explaining the frame, in pixels:
    the Chamfer terms' weighted mean (w_s D_sil + w_c D_cov + w_e D_edge) / (w_s + w_c
    + w_e), shape (N,). Well-tracked frames of a rendered walk: 0.3-0.4 px; a track
    that lost the person (a camouflaged body, a passer-by): 5 px and more."""
    return weighted_cost(Y, camera, feats, config) / (
        config.silhouette_weight + config.coverage_weight + config.edge_weight)


def log_likelihood(Y: np.ndarray, camera: Camera, feats: ChamferFeatures,
                   config: ChamferConfig = ChamferConfig(),
                   points: np.ndarray | None = None) -> np.ndarray:
    """log phi(I | Y) = -(w_s D_sil + w_c D_cov + w_e D_edge) / sigma, shape (N,)."""
    return costs_log_likelihood(chamfer_costs(Y, camera, feats, config, points), config)


def costs_log_likelihood(costs: dict[str, np.ndarray], config: ChamferConfig) -> np.ndarray:
    """:func:`log_likelihood` (N,) from the terms of :func:`chamfer_costs` (for callers
    that want a term, say D_edge, of the same pass too)."""
    return -weigh_costs(costs, config) / config.sigma_px
