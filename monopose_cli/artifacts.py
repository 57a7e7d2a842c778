"""The one HDF5 schema of monopose: every file it writes and reads.

Each artifact carries ``schema_version``, ``stage``, ``config`` (JSON),
``inputs_hash`` and ``config_hash`` attributes (FORMATS.md). Files are written to a
temporary name in the same folder and renamed into place when complete, so a
half-written file is never taken for a finished one.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
from pathlib import Path

import h5py
import numpy as np

from stages.errors import InputError
from stages.lift3d import PosePredictor
from stages.limbs3d import LIMBS
from stages.mocap import Clip
from stages.moe import MixtureOfExperts

SCHEMA_VERSION = 1


@contextlib.contextmanager
def atomic_path(path: Path | str):
    """A temporary name beside ``path`` (same extension, so writers that go by it still
    work) to write to; renamed onto ``path`` when the block ends without error, removed
    otherwise. A half-written file never carries the final name."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


@contextlib.contextmanager
def atomic_h5(path: Path | str):
    """Open ``path`` for writing through a temporary file, renamed on success."""
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            yield f


def open_h5(path: Path | str, what: str = "file") -> h5py.File:
    """Open an HDF5 file for reading; a missing or unreadable file is an InputError."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: {what} not found")
    try:
        return h5py.File(path, "r")
    except OSError:
        raise InputError(f"{path}: not an HDF5 file (truncated or of another kind)") from None


def stamp(f: h5py.File, stage: str, config: dict, inputs_hash: str) -> None:
    """The FORMATS.md attributes of an artifact."""
    text = json.dumps(config, sort_keys=True)
    f.attrs["schema_version"] = SCHEMA_VERSION
    f.attrs["stage"] = stage
    f.attrs["config"] = text
    f.attrs["config_hash"] = hashlib.sha256(text.encode()).hexdigest()[:16]
    f.attrs["inputs_hash"] = inputs_hash


def file_hash(*paths: Path | str) -> str:
    """A content hash of input files (what a stage's results depend on)."""
    h = hashlib.sha256()
    for p in paths:
        with open(p, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
    return h.hexdigest()[:16]


def array_digest(*arrays: np.ndarray) -> str:
    """A content hash of arrays (their dtypes, shapes and bytes)."""
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]


def open_artifact(path: Path | str, stage: str) -> h5py.File:
    """Open an artifact for reading, checking that it is one of ``stage``'s."""
    f = open_h5(path)
    got = f.attrs.get("stage")
    if got != stage:
        f.close()
        raise InputError(f"{path}: not a '{stage}' file (stage attribute: {got!r})")
    version = f.attrs.get("schema_version")
    if version != SCHEMA_VERSION:
        f.close()
        version = version.item() if isinstance(version, np.generic) else version
        raise InputError(f"{path}: schema version {version!r}, this monopose reads "
                         f"{SCHEMA_VERSION}")
    return f


# --------------------------------------------------------------------- mocap
def write_mocap(path: Path | str, clips: list[Clip], config: dict) -> None:
    """``mocap.h5``: one group per clip with its pose vectors Y (T, 47)."""
    with atomic_h5(path) as f:
        stamp(f, "data", config, hashlib.sha256(
            "".join(c.name + str(c.Y.tobytes()[:64]) for c in clips).encode()).hexdigest()[:16])
        g = f.create_group("clips")
        for i, c in enumerate(clips):
            d = g.create_dataset(f"{i:03d}", data=c.Y.astype(np.float64))
            d.attrs.update(name=c.name, action=c.action, split=c.split, fps=c.fps,
                           source=c.source)
            d.attrs["layout"] = "Xi(3) Gamma(4, wxyz) theta(10x4: " \
                                "chest neck right_hip right_knee right_shoulder right_elbow " \
                                "left_hip left_knee left_shoulder left_elbow)"


def read_mocap(path: Path | str) -> list[Clip]:
    with open_artifact(path, "data") as f:
        return [Clip(name=d.attrs["name"], action=d.attrs["action"], split=d.attrs["split"],
                     fps=float(d.attrs["fps"]), Y=d[()], source=d.attrs["source"])
                for d in (f["clips"][k] for k in sorted(f["clips"]))]


# -------------------------------------------------------------------- models
def _write_moe(g: h5py.Group, model: MixtureOfExperts) -> None:
    params, arrays = model.get_state()
    g.attrs["params"] = json.dumps(params)
    for name, arr in arrays.items():
        g.create_dataset(name, data=arr)


def _read_moe(g: h5py.Group) -> MixtureOfExperts:
    return MixtureOfExperts.from_state(json.loads(g.attrs["params"]),
                                       {k: g[k][()] for k in g})


def save_predictor(path: Path | str, predictor: PosePredictor, config: dict,
                   inputs_hash: str, extra: dict | None = None,
                   temporal_rates: np.ndarray | None = None,
                   heading: tuple[float, float, float] | None = None,
                   limb_library: dict[str, np.ndarray] | None = None) -> None:
    """``models/ACTION.h5``: both MoEs, the feature options, the config and what the
    tracker (§6) learns from the train clips: the rates of change per pose coordinate
    (its Sigma_T), ``heading`` = (forward speed m/s, spread m/s, time scale s) of
    :class:`stages.track3d.Heading` and the limbs' configurations
    (:func:`stages.limbs3d.limb_library`)."""
    with atomic_h5(path) as f:
        stamp(f, "train-moe", config, inputs_hash)
        f.attrs["kind"] = "pose-predictor"
        f.attrs["part_scale"] = bool(predictor.part_scale)
        if predictor.ground_height is not None:
            f.attrs["ground_height"] = float(predictor.ground_height)
        f.attrs["ground_weight"] = float(predictor.ground_weight)
        for k, v in (extra or {}).items():
            f.attrs[k] = v
        _write_moe(f.create_group("theta"), predictor.theta_model)
        _write_moe(f.create_group("gamma"), predictor.gamma_model)
        if temporal_rates is not None:
            d = f.create_dataset("temporal_rates", data=np.asarray(temporal_rates, float))
            d.attrs["units"] = "pose units per second (RMS of frame-to-frame change)"
        if heading is not None:
            d = f.create_dataset("heading", data=np.asarray(heading, float))
            d.attrs["fields"] = "forward speed (m/s), spread (m/s), velocity time scale (s)"
        if limb_library is not None:
            g = f.create_group("limb_library")
            g.attrs["meaning"] = ("per limb: the two joint quaternions (root joint first, "
                                  "w first) of each configuration")
            for limb, configs in limb_library.items():
                g.create_dataset(limb, data=np.asarray(configs, float))


def load_predictor(path: Path | str) -> tuple[PosePredictor, dict]:
    """The predictor and its config; refuses files of another kind or version."""
    with open_artifact(path, "train-moe") as f:
        if f.attrs.get("kind") != "pose-predictor" or "theta" not in f or "gamma" not in f:
            raise InputError(f"{path}: not a monopose MoE model")
        try:
            gh = f.attrs.get("ground_height")
            pred = PosePredictor(_read_moe(f["theta"]), _read_moe(f["gamma"]),
                                 bool(f.attrs["part_scale"]),
                                 None if gh is None else float(gh),
                                 float(f.attrs.get("ground_weight", 0.0)))
        except (KeyError, ValueError, TypeError) as exc:
            raise InputError(f"{path}: damaged MoE model ({exc})") from None
        return pred, json.loads(f.attrs["config"])


def load_temporal_rates(path: Path | str) -> np.ndarray:
    """The train clips' rates of change (47,) stored with a MoE model."""
    with open_artifact(path, "train-moe") as f:
        if "temporal_rates" not in f or f["temporal_rates"].shape != (47,):
            raise InputError(f"{path}: the model has no temporal rates for tracking; "
                             f"retrain it with `monopose train-moe`")
        return f["temporal_rates"][()]


def load_heading(path: Path | str) -> tuple[float, float, float]:
    """The train clips' heading model (forward speed, spread, time scale) stored with a
    MoE model."""
    with open_artifact(path, "train-moe") as f:
        if "heading" not in f or f["heading"].shape != (3,):
            raise InputError(f"{path}: the model has no heading model for tracking; "
                             f"retrain it with `monopose train-moe`")
        return tuple(float(x) for x in f["heading"][()])


def load_limb_library(path: Path | str) -> dict[str, np.ndarray]:
    """The train clips' limb configurations (limb -> (L, 8)) stored with a MoE model."""
    with open_artifact(path, "train-moe") as f:
        g = f.get("limb_library")
        if g is None or any(k not in g or g[k].ndim != 2 or g[k].shape[1] != 8
                            for k in LIMBS):
            raise InputError(f"{path}: the model has no limb library for tracking; "
                             f"retrain it with `monopose train-moe`")
        return {k: g[k][()] for k in LIMBS}


# ------------------------------------------------------------ 2D limb model
LIMB_ARRAYS = ("weights", "means", "covariances", "depth_rank", "can_occlude", "view_prior")


def save_limb_model(path: Path | str, model, config: dict, inputs_hash: str,
                    extra: dict | None = None) -> None:
    """``models/body2d_ACTION.h5``: the view-based 2D loose-limbed model."""
    from stages.limbs2d import DIRECTED_EDGES
    with atomic_h5(path) as f:
        stamp(f, "train-limbs", config, inputs_hash)
        f.attrs["kind"] = "limb-model"
        f.attrs["directed_edges"] = json.dumps(DIRECTED_EDGES)
        for k, v in (extra or {}).items():
            f.attrs[k] = v
        for name in LIMB_ARRAYS:
            f.create_dataset(name, data=getattr(model, name))


def load_limb_model(path: Path | str):
    """The :class:`stages.limbs2d.LimbModel` of a train-limbs file."""
    from stages.limbs2d import DIRECTED_EDGES, LimbModel
    with open_artifact(path, "train-limbs") as f:
        if f.attrs.get("kind") != "limb-model" or any(n not in f for n in LIMB_ARRAYS):
            raise InputError(f"{path}: not a monopose 2D limb model")
        if json.loads(f.attrs["directed_edges"]) != [list(e) for e in DIRECTED_EDGES]:
            raise InputError(f"{path}: limb model of another body graph")
        return LimbModel(**{n: f[n][()] for n in LIMB_ARRAYS}), json.loads(f.attrs["config"])
