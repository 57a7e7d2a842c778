"""Configuration: frozen dataclasses with defaults, one TOML file per action in
``configs/``, CLI overrides on top. Unknown keys and out-of-range values are
errors naming the key; the resolved config and its hash go into each artifact.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

from stages.chamfer import ChamferConfig
from stages.errors import ConfigError
from stages.lift3d import BeliefSampling, ViewSampling
from stages.nbp2d import Nbp2dConfig
from stages.track3d import TrackConfig
from stages.mocap import ACTIONS

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"


@dataclass(frozen=True)
class MoeConfig:
    """The two Mixtures of Experts of §5: p(theta|X) and p(Gamma|X)."""

    theta_experts: int = 10
    theta_ridge: float = 1.0
    gamma_experts: int = 10
    gamma_ridge: float = 1.0
    max_iter: int = 60
    seed: int = 0
    part_scale: bool = False
    ground_weight: float = 3.0   # feet-on-the-ground equation of the depth solve (0: off)
    limb_library: int = 120      # limb configurations kept for the tracker's re-seating
                                 # of whole limbs (stages.limbs3d), per limb


@dataclass(frozen=True)
class EvalConfig:
    """The cameras of eval-moe: the test clips seen from ``azimuths`` directions."""

    azimuths: int = 8
    elevation_deg: float = 10.0
    distance_m: float = 5.0
    focal: float = 600.0
    width: int = 640
    height: int = 480


@dataclass(frozen=True)
class SweepConfig:
    """sweep-moe (Fig. 5): experts x lambda grid, averaged over seeds, validated on a
    held-out *train* clip (never a test clip)."""

    experts: tuple = (1, 2, 5, 10, 15, 20)
    ridges: tuple = (0.01, 0.1, 1.0, 10.0, 100.0)
    seeds: int = 4
    validation_clip: str = ""
    views_per_pose: int = 12
    max_iter: int = 30


@dataclass(frozen=True)
class LimbsConfig:
    """train-limbs: the 2D loose-limbed model (§4.3)."""

    views_per_pose: int = 16
    components: int = 6
    overlap_fraction: float = 0.05
    seed: int = 0


@dataclass(frozen=True)
class ActionConfig:
    """Everything that trains and evaluates one action's models."""

    action: str = "walking"
    views: ViewSampling = field(default_factory=ViewSampling)
    moe: MoeConfig = field(default_factory=MoeConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    sweep: SweepConfig = field(default_factory=SweepConfig)
    limbs: LimbsConfig = field(default_factory=LimbsConfig)
    nbp2d: Nbp2dConfig = field(default_factory=Nbp2dConfig)
    predict: BeliefSampling = field(default_factory=BeliefSampling)
    track: TrackConfig = field(default_factory=TrackConfig)
    chamfer: ChamferConfig = field(default_factory=ChamferConfig)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    def hash(self) -> str:
        return config_hash(self.to_dict())


def config_hash(d: dict) -> str:
    """A short, stable hash of a JSON-able configuration."""
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


_SECTIONS = {"views": ViewSampling, "moe": MoeConfig, "eval": EvalConfig, "sweep": SweepConfig,
             "limbs": LimbsConfig, "nbp2d": Nbp2dConfig, "predict": BeliefSampling,
             "track": TrackConfig, "chamfer": ChamferConfig}


def _coerce(cls, section: str, key: str, value, default, source: str):
    name = f"{section}.{key}"
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"{source}: '{name}' must be true or false, got {value!r}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{source}: '{name}' must be an integer, got {value!r}")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{source}: '{name}' must be a number, got {value!r}")
        return float(value)
    if isinstance(default, tuple):
        if not isinstance(value, (list, tuple)) or len(value) == 0:
            raise ConfigError(f"{source}: '{name}' must be a non-empty list, got {value!r}")
        kind = type(default[0]) if default else float
        try:
            return tuple(kind(v) for v in value)
        except (TypeError, ValueError):
            raise ConfigError(f"{source}: '{name}' must be a list of numbers") from None
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ConfigError(f"{source}: '{name}' must be a string, got {value!r}")
        return value
    return value


def _section(cls, section: str, values: dict, base, source: str):
    if not isinstance(values, dict):
        raise ConfigError(f"{source}: [{section}] must be a table")
    fields = {f.name for f in dataclasses.fields(cls)}
    changes = {}
    for key, value in values.items():
        if key not in fields:
            raise ConfigError(f"{source}: unknown key '{section}.{key}' "
                              f"(known: {', '.join(sorted(fields))})")
        changes[key] = _coerce(cls, section, key, value, getattr(base, key), source)
    return dataclasses.replace(base, **changes)


def validate(cfg: ActionConfig, source: str = "config") -> ActionConfig:
    """Range checks; raises ConfigError naming the key."""
    checks = [
        (cfg.action in ACTIONS, "action", f"must be one of {', '.join(ACTIONS)}"),
        (cfg.views.views_per_pose >= 1, "views.views_per_pose", "must be >= 1"),
        (len(cfg.views.elevation_deg) == 2 and -89 <= cfg.views.elevation_deg[0]
         <= cfg.views.elevation_deg[1] <= 89, "views.elevation_deg",
         "must be [low, high] within -89..89 degrees"),
        (len(cfg.views.distance_m) == 2 and 0 < cfg.views.distance_m[0]
         <= cfg.views.distance_m[1], "views.distance_m", "must be [near, far] > 0 metres"),
        (cfg.moe.theta_experts >= 1, "moe.theta_experts", "must be >= 1"),
        (cfg.moe.gamma_experts >= 1, "moe.gamma_experts", "must be >= 1"),
        (cfg.moe.theta_ridge >= 0, "moe.theta_ridge", "must be >= 0"),
        (cfg.moe.gamma_ridge >= 0, "moe.gamma_ridge", "must be >= 0"),
        (cfg.moe.max_iter >= 1, "moe.max_iter", "must be >= 1"),
        (cfg.moe.ground_weight >= 0, "moe.ground_weight", "must be >= 0"),
        (cfg.moe.limb_library >= 1, "moe.limb_library", "must be >= 1"),
        (cfg.eval.azimuths >= 1, "eval.azimuths", "must be >= 1"),
        (-89 <= cfg.eval.elevation_deg <= 89, "eval.elevation_deg", "must be within -89..89"),
        (cfg.eval.distance_m > 0, "eval.distance_m", "must be > 0"),
        (cfg.eval.focal > 0, "eval.focal", "must be > 0"),
        (cfg.eval.width > 0 and cfg.eval.height > 0, "eval.width/height", "must be > 0"),
        (all(e >= 1 for e in cfg.sweep.experts), "sweep.experts", "must all be >= 1"),
        (all(r >= 0 for r in cfg.sweep.ridges), "sweep.ridges", "must all be >= 0"),
        (cfg.sweep.seeds >= 1, "sweep.seeds", "must be >= 1"),
        (cfg.sweep.views_per_pose >= 1, "sweep.views_per_pose", "must be >= 1"),
        (cfg.sweep.max_iter >= 1, "sweep.max_iter", "must be >= 1"),
        (cfg.limbs.views_per_pose >= 1, "limbs.views_per_pose", "must be >= 1"),
        (1 <= cfg.limbs.components <= 50, "limbs.components", "must be 1..50"),
        (0 <= cfg.limbs.overlap_fraction <= 1, "limbs.overlap_fraction", "must be 0..1"),
        (cfg.nbp2d.n_particles >= 10, "nbp2d.n_particles", "must be >= 10"),
        (cfg.nbp2d.n_iter >= 1, "nbp2d.n_iter", "must be >= 1"),
        (1 <= cfg.nbp2d.views <= 8, "nbp2d.views", "must be 1..8"),
        (len(cfg.nbp2d.bandwidth) == 5 and min(cfg.nbp2d.bandwidth) > 0, "nbp2d.bandwidth",
         "must be 5 positive numbers (u, v, phi, s, f)"),
        (cfg.nbp2d.union_weight >= 0, "nbp2d.union_weight", "must be >= 0"),
        (cfg.nbp2d.refine_sweeps >= 0, "nbp2d.refine_sweeps", "must be >= 0"),
        (cfg.nbp2d.screen in ("tree", "pampas"), "nbp2d.screen", "must be 'tree' or 'pampas'"),
        (cfg.nbp2d.union_block_sweeps >= 0, "nbp2d.union_block_sweeps", "must be >= 0"),
        (cfg.nbp2d.torso_starts >= 0, "nbp2d.torso_starts", "must be >= 0"),
        (cfg.nbp2d.colour_weight >= 0, "nbp2d.colour_weight", "must be >= 0"),
        (cfg.nbp2d.colour_frames >= 1, "nbp2d.colour_frames", "must be >= 1"),
        (cfg.nbp2d.label_sigma_px > 0, "nbp2d.label_sigma_px", "must be > 0"),
        (cfg.nbp2d.identity_motion_px > 0, "nbp2d.identity_motion_px", "must be > 0"),
        (cfg.nbp2d.identity_cost >= 0, "nbp2d.identity_cost", "must be >= 0"),
        (cfg.nbp2d.identity_edge_weight >= 0, "nbp2d.identity_edge_weight", "must be >= 0"),
        (cfg.track.label_sigma_px > 0, "track.label_sigma_px", "must be > 0"),
        (cfg.predict.poses_2d >= 1, "predict.poses_2d", "must be >= 1"),
        (cfg.predict.train_noise_px >= 0, "predict.train_noise_px", "must be >= 0"),
        (cfg.views.noise_px >= 0, "views.noise_px", "must be >= 0"),
        (cfg.predict.per_pose >= 1, "predict.per_pose", "must be >= 1"),
        (cfg.track.n_particles >= 10, "track.n_particles", "must be >= 10"),
        (cfg.track.temporal_scale > 0, "track.temporal_scale", "must be > 0"),
        (cfg.track.proposal_bandwidth > 0, "track.proposal_bandwidth", "must be > 0"),
        (cfg.track.min_std > 0, "track.min_std", "must be > 0"),
        (cfg.track.estimate in ("mean", "map"), "track.estimate", "must be 'mean' or 'map'"),
        (cfg.track.ground_sigma_m >= 0, "track.ground_sigma_m", "must be >= 0"),
        (cfg.track.balance_m >= 0, "track.balance_m", "must be >= 0"),
        (0 <= cfg.track.ground_air_weight < 1, "track.ground_air_weight",
         "must be in [0, 1)"),
        (cfg.track.ground_air_sigma_m > 0, "track.ground_air_sigma_m", "must be > 0"),
        (cfg.track.refine_iter >= 0, "track.refine_iter", "must be >= 0"),
        (cfg.track.reseat_sweeps >= 0, "track.reseat_sweeps", "must be >= 0"),
        (cfg.track.rounds >= 1, "track.rounds", "must be >= 1"),
        (cfg.track.restarts >= 1, "track.restarts", "must be >= 1"),
        (cfg.track.motion_m_per_s > 0, "track.motion_m_per_s", "must be > 0"),
        (cfg.track.heading_depth_noise >= 0, "track.heading_depth_noise", "must be >= 0"),
        (cfg.track.mirror_refine_iter >= 0, "track.mirror_refine_iter", "must be >= 0"),
        (cfg.track.reading_edge_weight >= 0, "track.reading_edge_weight", "must be >= 0"),
        (cfg.track.smooth_s >= 0, "track.smooth_s", "must be >= 0"),
        (cfg.track.refit_root_m >= 0, "track.refit_root_m", "must be >= 0"),
        (cfg.track.width_tolerance >= 0, "track.width_tolerance", "must be >= 0"),
        (cfg.track.width_settle >= 0, "track.width_settle", "must be >= 0"),
        (cfg.track.width_passes >= 1, "track.width_passes", "must be >= 1"),
        (0 <= cfg.track.outlier_weight < 1, "track.outlier_weight", "must be within 0..1"),
        (cfg.track.outlier_scale >= 1, "track.outlier_scale", "must be >= 1"),
        (cfg.track.refine_sigma_px > 0, "track.refine_sigma_px", "must be > 0"),
        (cfg.track.refine_root_m > 0, "track.refine_root_m", "must be > 0"),
        (cfg.chamfer.truncate_px > 0, "chamfer.truncate_px", "must be > 0"),
        (cfg.chamfer.sigma_px > 0, "chamfer.sigma_px", "must be > 0"),
        (0 < cfg.chamfer.fg_threshold < 1, "chamfer.fg_threshold", "must be within 0..1"),
        (min(cfg.chamfer.silhouette_weight, cfg.chamfer.coverage_weight,
             cfg.chamfer.edge_weight) >= 0, "chamfer.*_weight", "must be >= 0"),
        (cfg.chamfer.along >= 1 and cfg.chamfer.across >= 1, "chamfer.along/across",
         "must be >= 1"),
        (0.2 <= cfg.chamfer.radius_scale <= 5, "chamfer.radius_scale",
         "must be within 0.2..5 (the body's radii times this)"),
        (cfg.chamfer.person_margin >= 0, "chamfer.person_margin",
         "must be >= 0 (0: the whole foreground)"),
    ]
    for ok, key, msg in checks:
        if not ok:
            raise ConfigError(f"{source}: '{key}' {msg}")
    return cfg


def load_config(action: str | None = None, path: Path | str | None = None,
                option: str = "--action") -> ActionConfig:
    """The resolved config: defaults, then ``configs/ACTION.toml`` (or ``path``).
    ``option`` is the command-line option that named the action (for the errors)."""
    if action is not None and action not in ACTIONS:
        raise ConfigError(f"{option}: unknown action '{action}' "
                          f"(known: {', '.join(ACTIONS)})")
    if path is None:
        if action is None:
            raise ConfigError(f"{option}: give an action or a --config file")
        path = CONFIG_DIR / f"{action}.toml"
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: config file not found")
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    cfg = ActionConfig(action=action or "walking")
    for key, value in data.items():
        if key == "action":
            if action is not None and value != action:
                raise ConfigError(f"{path}: action '{value}' does not match {option} {action}")
            cfg = dataclasses.replace(cfg, action=value)
        elif key in _SECTIONS:
            cfg = dataclasses.replace(
                cfg, **{key: _section(_SECTIONS[key], key, value, getattr(cfg, key), str(path))})
        else:
            raise ConfigError(f"{path}: unknown key '{key}' "
                              f"(known: action, {', '.join(_SECTIONS)})")
    return validate(cfg, str(path))


def override(cfg: ActionConfig, section: str, source: str = "option", **values) -> ActionConfig:
    """CLI overrides on top of a config; ``None`` values are left alone."""
    values = {k: v for k, v in values.items() if v is not None}
    if not values:
        return cfg
    new = dataclasses.replace(getattr(cfg, section), **values)
    return validate(dataclasses.replace(cfg, **{section: new}), source)
