"""The ``track`` and ``infer`` commands: parse the options, call the jobs."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from .backend_opts import BackendOpt, LabelsOpt, SchedulerOpt
from .config import load_config, override
from .runner import check_jobs


def _truth_line(run: Path, truth: Path) -> str:
    from .eval_job import evaluate_run
    r = evaluate_run(run, truth, figures=False)
    parts = []
    if "nbp2d" in r:
        parts.append(f"2D {r['nbp2d']['mean_px']:.1f} px")
    for k in ("moe", "track"):
        if k in r:
            parts.append(f"{k} {r[k]['mean_mm']:.1f} mm (rel {r[k]['rel_mm']:.1f}, "
                         f"PA {r[k]['pa_mm']:.1f})")
    return "against the truth: " + "; ".join(parts)


def _echo_fit(r: dict) -> None:
    """The track's image-fit line, and a warning on stderr when many frames fit badly."""
    from .track_job import fit_lines
    for line, warning in fit_lines(r):
        typer.echo(line, err=warning)


def register(app: typer.Typer) -> None:
    """Add ``track`` and ``infer`` to ``app``."""

    @app.command()
    def track(run: Path = typer.Argument(..., help="A run folder with moe.h5."),
              model: Path = typer.Option(Path("build/models/walking.h5"), "--model", "-m",
                                         help="The train-moe model (its temporal rates give "
                                              "Sigma_T)."),
              action: str = typer.Option("walking", "--action", "-a",
                                         help="Whose config [track] and [chamfer] to use."),
              config: Optional[Path] = typer.Option(None, "--config", help="A config TOML."),
              particles: Optional[int] = typer.Option(None, "--particles",
                                                      help="Particles per frame."),
              jobs: int = typer.Option(-1, "--jobs", "-j", help="Workers for the image "
                                       "features (-1: all cores)."),
              force: bool = typer.Option(False, "--force", help="Recompute."),
              quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
              truth: Optional[Path] = typer.Option(None, "--truth",
                                                   help="truth.h5: print the errors."),
              backend: str = BackendOpt, scheduler: Optional[str] = SchedulerOpt):
        """Track in 3D (§6): non-parametric BP forward and backward in time over the
        video, with the MoE proposals of each frame, temporal potentials N(0, Sigma_T)
        learned from the train clips and the Chamfer likelihood of the projected
        cylinders against silhouette and edges. Writes RUN/track.h5 (pose T x 47,
        markers3d T x 15 x 3 mm world, samples, weights)."""
        from .runner import use_backend
        from .track_job import run_track
        check_jobs(jobs)
        cfg = override(load_config(action, config), "track", "--particles",
                       n_particles=particles)
        with use_backend(backend, scheduler):
            r = run_track(run, model, cfg.track, cfg.chamfer, jobs, force, not quiet)
        typer.echo(f"{'reused' if r['cached'] else 'wrote'} {r['out']} ({r['frames']} frames)")
        _echo_fit(r)
        if truth is not None:
            typer.echo(_truth_line(run, truth))

    @app.command()
    def infer(video: Path = typer.Argument(..., help="The video (any codec OpenCV reads)."),
              camera: Path = typer.Option(..., "--camera", "-c", help="camera.json."),
              background: Optional[Path] = typer.Option(None, "--background", "-b",
                                                        help="The empty scene (default: "
                                                             "estimated from the video)."),
              model: str = typer.Option("walking", "--model", "-m",
                                        help="The action whose models to use: walking or "
                                             "dancing (trained first if missing)."),
              out: Path = typer.Option(..., "--out", "-o", help="The run folder."),
              config: Optional[Path] = typer.Option(None, "--config",
                                                    help="A config TOML (default "
                                                         "configs/ACTION.toml)."),
              models_dir: Path = typer.Option(Path("build/models"), "--models",
                                              help="Where the action's models live."),
              mocap: Path = typer.Option(Path("build/mocap.h5"), "--mocap",
                                         help="The mocap file (made if missing)."),
              jobs: int = typer.Option(-1, "--jobs", "-j", help="Workers (-1: all cores)."),
              force: bool = typer.Option(False, "--force", help="Recompute every stage."),
              quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bars."),
              truth: Optional[Path] = typer.Option(None, "--truth",
                                                   help="truth.h5: print the errors."),
              labels: Optional[Path] = LabelsOpt,
              backend: str = BackendOpt, scheduler: Optional[str] = SchedulerOpt):
        """A calibrated video in, tracked 3D poses out: proposals -> nbp2d ->
        predict-moe -> track into one run folder, each stage cached and resumable."""
        from .infer_job import run_infer
        from .runner import use_backend
        check_jobs(jobs)
        cfg = load_config(model, config, option="--model")
        with use_backend(backend, scheduler):
            r = run_infer(video, camera, background, cfg, out, models_dir, mocap, jobs, force,
                          not quiet, labels)
        s = r["seconds"]
        typer.echo("stage seconds: " + ", ".join(f"{k} {v:.1f}" for k, v in s.items()))
        typer.echo(f"results in {r['out']}: track.h5 (pose, markers3d), moe.h5, nbp2d.h5, "
                   f"proposals.h5")
        typer.echo(f"inferred {r['frames']} frames in {r['total_seconds']:.1f} s "
                   f"({r['frames'] / max(r['total_seconds'], 1e-9):.2f} frames/s)")
        _echo_fit(r)
        if truth is not None:
            typer.echo(_truth_line(out, truth))
