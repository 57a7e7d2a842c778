"""The monopose command line (Typer).

Each command parses its options, loads the config and calls one function of
:mod:`monopose_cli.jobs`. Library errors (:class:`stages.errors.MonoposeError`) become
one line on stderr and exit code 2, never a traceback.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import List, Optional

import typer

from .backend_opts import BackendOpt, LabelsOpt, SchedulerOpt
from .config import load_config, override
from .errors import MonoposeError

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  rich_markup_mode="markdown",
                  help="monopose: 3D human pose in world millimetres from one calibrated "
                       "video (Sigal & Black 2006: limb proposals, PAMPAS in 2D, a Mixture "
                       "of Experts from 2D to 3D, tracking in 3D).")

ActionOpt = typer.Option("walking", "--action", "-a", help="walking or dancing.")
ConfigOpt = typer.Option(None, "--config", help="A config TOML (default configs/ACTION.toml).")
MocapOpt = typer.Option(Path("build/mocap.h5"), "--mocap",
                        help="The mocap file of `monopose data` (made if missing).")


@app.command()
def data(out: Path = typer.Option(Path("build/mocap.h5"), "--out", "-o",
                                  help="The mocap file to write."),
         clip: Optional[List[Path]] = typer.Option(None, "--clip",
                                                   help="Extra clip files (DeepMimic JSON)."),
         action: Optional[str] = typer.Option(None, "--action",
                                              help="Action of the --clip files (train split).")):
    """Import the DeepMimic mocap clips (pybullet_data) and any --clip files into
    mocap.h5: per clip its name, action, train/test split, fps and the pose
    vectors Y (T x 47)."""
    from . import jobs
    if clip and action is None:
        raise MonoposeError("--action: give the action of the --clip files "
                            "(walking or dancing)")
    if action is not None:
        load_config(action)  # validates the action name
    clips = jobs.build_mocap(out, clip or [], action)
    for c in clips:
        typer.echo(f"{c.name:<28} {c.action:<8} {c.split:<5} {c.fps:5.1f} fps "
                   f"{len(c.Y):4d} frames")
    typer.echo(f"wrote {out} ({len(clips)} clips)")


@app.command("train-moe")
def train_moe(action: str = ActionOpt, config: Optional[Path] = ConfigOpt,
              mocap: Path = MocapOpt,
              out: Optional[Path] = typer.Option(None, "--out", "-o",
                                                 help="Default build/models/ACTION.h5."),
              experts: Optional[int] = typer.Option(None, "--experts",
                                                    help="Experts of both models."),
              lambda_theta: Optional[float] = typer.Option(None, "--lambda-theta",
                                                           help="Ridge of p(theta|X)."),
              lambda_gamma: Optional[float] = typer.Option(None, "--lambda-gamma",
                                                           help="Ridge of p(Gamma|X)."),
              views: Optional[int] = typer.Option(None, "--views",
                                                  help="Virtual cameras per training pose."),
              seed: Optional[int] = typer.Option(None, "--seed", help="Random seed.")):
    """Train the Mixture of Experts p(theta|X), p(Gamma|X) of an action (§5)."""
    from . import jobs
    cfg = load_config(action, config)
    cfg = override(cfg, "moe", "option", theta_experts=experts, gamma_experts=experts,
                   theta_ridge=lambda_theta, gamma_ridge=lambda_gamma, seed=seed)
    cfg = override(cfg, "views", "option", views_per_pose=views, seed=seed)
    out = out or Path("build/models") / f"{cfg.action}.h5"
    r = jobs.train_moe(cfg, mocap, out)
    typer.echo(f"trained {r['action']} on {r['pairs']} pairs in {r['seconds']:.1f} s "
               f"(EM iterations: theta {r['theta_iterations']}, Gamma "
               f"{r['gamma_iterations']}); wrote {r['out']}")


@app.command("eval-moe")
def eval_moe(model: Path = typer.Option(Path("build/models/walking.h5"), "--model", "-m",
                                        help="A model of train-moe."),
             mocap: Path = MocapOpt,
             as_json: bool = typer.Option(False, "--json", help="One JSON object on stdout."),
             plot: Optional[Path] = typer.Option(None, "--plot",
                                                 help="Per-frame error PNG (default next "
                                                      "to the model).")):
    """The 15-marker error (mm) of the MoE and two baselines (ridge, nearest
    neighbour) on the action's test clips from ground-truth 2D, seen from a ring
    of cameras."""
    from . import jobs
    plot = plot or model.with_name(model.stem + "_eval.png")
    res = jobs.eval_moe(model, mocap, plot)
    if as_json:
        keep = ("mean_mm", "rel_mm", "pa_mm", "per_marker_mm")
        out = {k: {x: res[k][x] for x in keep}
               for k in ("moe", "ridge", "nearest", "moe_refined")}
        out["moe"]["frames_per_second"] = res["moe"]["frames_per_second"]
        out["info"] = res["info"]
        typer.echo(json.dumps(out))
    else:
        typer.echo(jobs.format_eval_table(res))
        typer.echo(f"per-frame plot: {plot}")


@app.command("sweep-moe")
def sweep_moe(action: str = ActionOpt, config: Optional[Path] = ConfigOpt,
              mocap: Path = MocapOpt,
              out: Optional[Path] = typer.Option(None, "--out", "-o",
                                                 help="CSV (default build/sweep_ACTION.csv)."),
              experts: Optional[str] = typer.Option(None, "--experts",
                                                    help="Comma list, e.g. 1,2,5,10,15,20."),
              lambdas: Optional[str] = typer.Option(None, "--lambdas",
                                                    help="Comma list of ridge values."),
              seeds: Optional[int] = typer.Option(None, "--seeds", help="Seeds to average."),
              views: Optional[int] = typer.Option(None, "--views",
                                                  help="Virtual cameras per pose.")):
    """Fig. 5: validation error vs number of experts and lambda, averaged over
    seeds, on a held-out *train* clip (the test clips are never used)."""
    from . import jobs
    cfg = load_config(action, config)
    parse = lambda s, kind, name: None if s is None else _parse_list(s, kind, name)
    cfg = override(cfg, "sweep", "option", experts=parse(experts, int, "--experts"),
                   ridges=parse(lambdas, float, "--lambdas"), seeds=seeds,
                   views_per_pose=views)
    out = out or Path("build") / f"sweep_{cfg.action}.csv"
    rows = jobs.sweep_moe(cfg, mocap, out, out.with_suffix(".png"))
    typer.echo(f"{'experts':>8}{'lambda':>10}{'theta mm':>10}{'Gamma mm':>10}")
    for r in rows:
        typer.echo(f"{r['experts']:8d}{r['ridge']:10g}{r['theta_mm']:10.1f}"
                   f"{r['gamma_mm']:10.1f}")
    bt = min(rows, key=lambda r: r["theta_mm"])
    bg = min(rows, key=lambda r: r["gamma_mm"])
    typer.echo(f"best theta: M={bt['experts']} lambda={bt['ridge']:g}; best Gamma: "
               f"M={bg['experts']} lambda={bg['ridge']:g} (validation clip "
               f"{rows[0]['validation_clip']})")
    typer.echo(f"wrote {out} and {out.with_suffix('.png')}")


@app.command("train-limbs")
def train_limbs(action: str = ActionOpt, config: Optional[Path] = ConfigOpt,
                mocap: Path = MocapOpt,
                out: Optional[Path] = typer.Option(None, "--out", "-o",
                                                   help="Default build/models/body2d_ACTION.h5."),
                views: Optional[int] = typer.Option(None, "--views",
                                                    help="Virtual cameras per training pose."),
                components: Optional[int] = typer.Option(None, "--components",
                                                         help="Gaussians per conditional.")):
    """Learn the 2D loose-limbed model of §4.3 from the action's train clips: per view,
    the kinematic conditionals (Gaussian mixtures over relative part states), the
    depth order of the parts and which pairs can occlude."""
    from . import jobs
    cfg = load_config(action, config)
    cfg = override(cfg, "limbs", "option", views_per_pose=views, components=components)
    out = out or Path("build/models") / f"body2d_{cfg.action}.h5"
    r = jobs.train_limbs(cfg, mocap, out)
    typer.echo(f"trained the 2D limb model of {r['action']} on {r['poses']} poses in "
               f"{r['seconds']:.1f} s ({r['occlusion_pairs']} occlusion pairs over 8 views); "
               f"wrote {r['out']}")


@app.command("nbp2d")
def nbp2d_cmd(run: Path = typer.Argument(..., help="A run folder with proposals.h5."),
              model: Path = typer.Option(Path("build/models/body2d_walking.h5"), "--model",
                                         "-m", help="A train-limbs model."),
              action: str = typer.Option("walking", "--action", "-a",
                                         help="Whose config [nbp2d] to use."),
              config: Optional[Path] = ConfigOpt,
              particles: Optional[int] = typer.Option(None, "--particles", min=10,
                                                      help="Particles per belief (100)."),
              iterations: Optional[int] = typer.Option(None, "--iterations", min=1,
                                                       help="PAMPAS iterations (5)."),
              views: Optional[int] = typer.Option(None, "--views", min=1, max=8,
                                                  help="Views solved in full per frame (2)."),
              figures: Optional[str] = typer.Option(None, "--figures",
                                                    help="Frames for Fig. 2 PNGs, e.g. 0,10."),
              jobs: int = typer.Option(-1, "--jobs", help="Parallel workers (-1: all cores)."),
              force: bool = typer.Option(False, "--force", help="Recompute every frame."),
              quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
              truth: Optional[Path] = typer.Option(None, "--truth",
                                                   help="truth.h5: print the 2D error."),
              labels: Optional[Path] = LabelsOpt,
              backend: str = BackendOpt, scheduler: Optional[str] = SchedulerOpt):
    """Find the person in 2D (§4.3): PAMPAS on the view-based loose-limbed model with
    occlusion-sensitive likelihoods; the view by Viterbi over the video. Writes
    RUN/nbp2d.h5 (beliefs, view posterior, most likely pose, map/markers2d)."""
    from .nbp2d_job import nbp2d_accuracy, run_nbp2d
    from .runner import use_backend
    frames = _parse_list(figures, int, "--figures") if figures else []
    cfg = override(load_config(action, config), "nbp2d", "option", n_particles=particles,
                   n_iter=iterations, views=views).nbp2d
    with use_backend(backend, scheduler):
        r = run_nbp2d(run, model, cfg, jobs, force, not quiet, list(frames), labels)
    typer.echo(f"{r['out']} is up to date ({r['frames']} frames)" if r["cached"] else
               f"wrote {r['out']} ({r['frames']} frames)")
    if "exchanged" in r:
        typer.echo("limb identity: " + ", ".join(f"{p} read the other way in {n} frames"
                                                 for p, n in r["exchanged"].items())
                   + " (map/exchanged)")
    for p in r["figures"]:
        typer.echo(f"figure: {p}")
    if truth is not None:
        a = nbp2d_accuracy(run, truth)
        typer.echo(f"2D error of map/markers2d: {a['mean_px']:.1f} px "
                   f"({a['mirror_px']:.1f} px up to a left/right exchange)")


def _parse_list(text: str, kind, name: str) -> tuple:
    try:
        return tuple(kind(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise MonoposeError(f"{name}: expected a comma-separated list, got '{text}'") from None


@app.command("predict-moe")
def predict_moe(input: Path = typer.Argument(..., help="A run folder with nbp2d.h5, or an "
                                             "HDF5 file with 2D states 'X' (T x 10 x 5), "
                                             "e.g. a truth.h5."),
                model: Path = typer.Option(Path("build/models/walking.h5"), "--model", "-m",
                                           help="A train-moe model."),
                camera: Optional[Path] = typer.Option(None, "--camera", "-c",
                                                      help="camera.json (for a file of X; "
                                                           "a run folder knows its camera)."),
                out: Optional[Path] = typer.Option(None, "--out", "-o",
                                                   help="Default RUN/moe.h5 or moe.h5."),
                samples: int = typer.Option(100, "--samples", min=1,
                                            help="Samples of p(Y|X) per frame (file mode)."),
                poses_2d: int = typer.Option(10, "--poses-2d", min=1,
                                             help="2D poses drawn from the beliefs per frame "
                                                  "(run mode)."),
                per_pose: int = typer.Option(5, "--per-pose", min=1,
                                             help="Samples of p(Y|X) per 2D pose (run mode)."),
                seed: int = typer.Option(0, "--seed"),
                ground_weight: Optional[float] = typer.Option(
                    None, "--ground-weight", help="Weight of the feet-on-the-ground equation "
                    "of the depth solve (run mode; default: [predict] ground_weight of the "
                    "model's action config; < 0: the model's own)."),
                jobs: int = typer.Option(-1, "--jobs", "-j", help="Workers (-1: all cores)."),
                force: bool = typer.Option(False, "--force", help="Recompute every frame."),
                quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
                backend: str = BackendOpt, scheduler: Optional[str] = SchedulerOpt):
    """Map 2D poses to 3D (§5). On a run folder: for every frame, samples of
    p(Y|X) = p(Xi|X) p(Gamma|X) p(theta|X) with X drawn from the 2D beliefs of
    RUN/nbp2d.h5 (and their left/right-exchanged readings), placed in the world with
    the camera, and E[Y|X] of the most likely 2D pose -> RUN/moe.h5. On a file of
    2D states X: E[Y|X] and samples for each."""
    from . import jobs as jobs_mod
    if input.is_dir():
        from .moe_job import MoeRunConfig, run_predict_moe
        from .runner import check_jobs, use_backend
        cfg = MoeRunConfig(poses_2d=poses_2d, per_pose=per_pose, seed=seed,
                           ground_weight=ground_weight)     # None: the model's action's
        check_jobs(jobs)
        with use_backend(backend, scheduler):
            r = run_predict_moe(input, model, cfg, jobs, force, not quiet)
        typer.echo(f"wrote {r['out']}: {r['frames']} frames, {r['samples']} proposals each")
        return
    from .runner import check_backend
    check_backend(backend, scheduler)    # a file of X is one batch, computed here
    if camera is None:
        raise MonoposeError("--camera: needed for a file of 2D states")
    r = jobs_mod.predict_moe(input, model, camera, out or Path("moe.h5"), samples, seed)
    typer.echo(f"wrote {r['out']}: {r['frames']} frames, {r['samples']} samples each")
    if "truth" in r:
        t = r["truth"]
        typer.echo(f"E[Y|X] against the file's true markers: {t['mean_mm']:.1f} mm absolute, "
                   f"{t['rel_mm']:.1f} mm pelvis-relative, {t['pa_mm']:.1f} mm Procrustes")


from . import proposals_cmd  # noqa: E402
proposals_cmd.register(app)
from . import render_cmd  # noqa: E402
render_cmd.register(app)
from . import pipeline_cmd  # noqa: E402
pipeline_cmd.register(app)
from . import export_cmd  # noqa: E402
export_cmd.register(app)
from . import eval_cmd  # noqa: E402
eval_cmd.register(app)
from . import show_cmd  # noqa: E402
show_cmd.register(app)
def main() -> None:
    """Entry point: run the app, turning library errors into one line and exit 2."""
    try:
        app(standalone_mode=False)
    except MonoposeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
    except Exception as exc:  # click's own usage errors
        if isinstance(exc, _click_classes("ClickException")):
            exc.show()
            sys.exit(exc.exit_code)
        if isinstance(exc, _click_classes("Abort")):
            sys.exit(1)
        raise


def _click_classes(name: str) -> tuple:
    """click's exception class ``name``, and typer's copy of it (typer >= 0.2x vendors
    click as ``typer._click``, whose exceptions are not click's)."""
    import click
    classes = [getattr(click.exceptions, name)]
    try:
        from typer._click import exceptions as vendored
        classes.append(getattr(vendored, name))
    except (ImportError, AttributeError):
        pass
    return tuple(classes)
