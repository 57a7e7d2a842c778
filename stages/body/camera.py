"""The calibrated pinhole camera of FORMATS.md (OpenCV convention).

World to camera: ``x_cam = R @ X_world + t``; pixel = K @ x_cam / z, then OpenCV's
distortion model (k1, k2, p1, p2, k3).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..errors import InputError


@dataclass(frozen=True)
class Camera:
    """A calibrated camera.

    Attributes
    ----------
    width, height : int
        Image size in pixels.
    K : ndarray of shape (3, 3)
        Intrinsics.
    R : ndarray of shape (3, 3)
        World-to-camera rotation.
    t : ndarray of shape (3,)
        World-to-camera translation (metres).
    dist : ndarray of shape (5,)
        OpenCV distortion (k1, k2, p1, p2, k3); zeros for none.
    """

    width: int
    height: int
    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))

    @property
    def focal(self) -> float:
        """Mean focal length in pixels."""
        return 0.5 * float(self.K[0, 0] + self.K[1, 1])

    @property
    def centre(self) -> np.ndarray:
        """Camera centre in world coordinates, shape (3,)."""
        return -self.R.T @ self.t

    @property
    def has_distortion(self) -> bool:
        return bool(np.any(self.dist != 0))

    # ------------------------------------------------------------------ geometry
    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """World points (..., 3) to camera coordinates (..., 3)."""
        return np.asarray(points, float) @ self.R.T + self.t

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixels (..., 2) of world points (..., 3), with distortion.

        Points behind the camera get NaN.
        """
        return self.project_camera(self.to_camera(points))

    def project_camera(self, pc: np.ndarray) -> np.ndarray:
        """Pixels (..., 2) of camera-coordinate points (..., 3) (:meth:`to_camera`), with
        distortion; points behind the camera get NaN."""
        z = pc[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xn = pc[..., :2] / z[..., None]
        xn = self.distort(xn)
        uv = xn @ self.K[:2, :2].T + self.K[:2, 2]
        uv[z <= 1e-9] = np.nan
        return uv

    def distort(self, xn: np.ndarray) -> np.ndarray:
        """OpenCV's radial-tangential distortion of normalised coordinates (..., 2)."""
        if not self.has_distortion:
            return xn
        k1, k2, p1, p2, k3 = self.dist
        x, y = xn[..., 0], xn[..., 1]
        r2 = x * x + y * y
        radial = 1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        return np.stack([xd, yd], axis=-1)

    def normalised(self, pixels: np.ndarray) -> np.ndarray:
        """Undistorted normalised image coordinates (x/z, y/z) of pixels (..., 2)."""
        pixels = np.asarray(pixels, dtype=float)
        shape = pixels.shape
        flat = pixels.reshape(-1, 1, 2)
        out = np.full(flat.shape, np.nan)
        ok = np.all(np.isfinite(flat), axis=-1)[:, 0]
        if ok.any():
            out[ok] = cv2.undistortPoints(flat[ok], self.K, self.dist)
        return out.reshape(shape)

    # ------------------------------------------------------------------ files
    def to_json(self) -> dict:
        """The FORMATS.md camera dictionary."""
        return {"width": int(self.width), "height": int(self.height),
                "K": np.asarray(self.K).tolist(), "dist": np.asarray(self.dist).tolist(),
                "R": np.asarray(self.R).tolist(), "t": np.asarray(self.t).tolist()}

    def save(self, path: Path | str) -> None:
        Path(path).write_text(json.dumps(self.to_json(), indent=1))


def look_at(eye: np.ndarray, target: np.ndarray, width: int = 640, height: int = 480,
            focal: float = 600.0, up: np.ndarray = (0.0, 1.0, 0.0)) -> Camera:
    """A distortion-free camera at ``eye`` looking at ``target`` with no roll.

    Camera axes (OpenCV): z forward, x right, y down. With world up u and forward f,
    x = f x u / |f x u| and y = z x x.
    """
    eye, target, up = (np.asarray(v, float) for v in (eye, target, up))
    R = look_at_rotation(target - eye, up)
    K = np.array([[focal, 0, (width - 1) / 2], [0, focal, (height - 1) / 2], [0, 0, 1.0]])
    return Camera(width=int(width), height=int(height), K=K, R=R, t=-R @ eye)


def look_at_rotation(forward: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Rotations (..., 3, 3) whose rows are the camera axes x, y, z for viewing
    direction ``forward`` (..., 3) with ``up`` (..., 3) as the world's up."""
    f = forward / np.linalg.norm(forward, axis=-1, keepdims=True)
    x = np.cross(f, up)
    x = x / np.linalg.norm(x, axis=-1, keepdims=True)
    y = np.cross(f, x)
    return np.stack([x, y, f], axis=-2)


def orbit_camera(target: np.ndarray, azimuth_deg: float, elevation_deg: float,
                 distance: float, width: int = 640, height: int = 480,
                 focal: float = 600.0) -> Camera:
    """A camera on a sphere around ``target``, looking at it with no roll.

    Azimuth is measured about world +Y from the +x axis (0 deg: the camera sits on
    the +x side; 90 deg: on the -z side), elevation above the horizontal plane,
    ``distance`` in metres.
    """
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    offset = distance * np.array([math.cos(el) * math.cos(az), math.sin(el),
                                  -math.cos(el) * math.sin(az)])
    return look_at(np.asarray(target, float) + offset, target, width, height, focal)


# ---------------------------------------------------------------------- loading
def _matrix(data: dict, key: str, shape: tuple, path: Path) -> np.ndarray:
    if key not in data:
        raise InputError(f"{path}: camera file has no '{key}'")
    try:
        arr = np.asarray(data[key], dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{path}: camera '{key}' is not numeric") from None
    if arr.shape != shape:
        raise InputError(f"{path}: camera '{key}' has shape {arr.shape}, expected {shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{path}: camera '{key}' has non-finite values")
    return arr


def camera_from_dict(data: dict, path: Path | str = "camera") -> Camera:
    """Validate a FORMATS.md camera dictionary and build a :class:`Camera`.

    Raises
    ------
    InputError
        Missing keys, wrong shapes, NaN, a non-rotation R (|det - 1| > 1e-6 or not
        orthonormal), non-positive focal lengths or image size.
    """
    path = Path(path)
    if not isinstance(data, dict):
        raise InputError(f"{path}: camera file must hold a JSON object")
    for key in ("width", "height"):
        if key not in data:
            raise InputError(f"{path}: camera file has no '{key}'")
        v = data[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or v != int(v) or v <= 0:
            raise InputError(f"{path}: camera '{key}' must be a positive integer, got {v!r}")
    K = _matrix(data, "K", (3, 3), path)
    R = _matrix(data, "R", (3, 3), path)
    t = _matrix(data, "t", (3,), path)
    dist = _matrix(data, "dist", (5,), path) if "dist" in data else np.zeros(5)
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise InputError(f"{path}: camera focal lengths must be positive, got "
                         f"fx={K[0, 0]:g}, fy={K[1, 1]:g}")
    if abs(np.linalg.det(R) - 1) > 1e-6 or not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
        raise InputError(f"{path}: camera 'R' is not a rotation (det {np.linalg.det(R):.6f}, "
                         "must be orthonormal with det 1)")
    return Camera(width=int(data["width"]), height=int(data["height"]), K=K, R=R, t=t,
                  dist=dist)


def load_camera(path: Path | str) -> Camera:
    """Read and validate a camera file (FORMATS.md)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: camera file not found")
    try:
        data = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{path}: camera file is not valid JSON ({exc})") from None
    return camera_from_dict(data, path)
