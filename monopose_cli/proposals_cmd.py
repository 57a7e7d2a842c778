"""The ``monopose proposals`` command: parse the options, call
:func:`monopose_cli.proposals_job.run_proposals`."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from .backend_opts import BackendOpt, SchedulerOpt


def register(app: typer.Typer) -> None:
    """Add the ``proposals`` command to ``app``."""

    @app.command()
    def proposals(
        video: Path = typer.Argument(..., help="The video (any codec OpenCV reads)."),
        camera: Path = typer.Option(..., "--camera", "-c", help="camera.json (FORMATS.md)."),
        background: Optional[Path] = typer.Option(None, "--background", "-b",
                                                  help="The empty scene (default: "
                                                       "estimated from the video)."),
        out: Path = typer.Option(..., "--out", "-o", help="The run folder; writes "
                                 "RUN/proposals.h5."),
        jobs: int = typer.Option(-1, "--jobs", "-j", help="Worker processes (-1: all "
                                 "cores)."),
        force: bool = typer.Option(False, "--force", help="Recompute every frame."),
        quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
        backend: str = BackendOpt,
        scheduler: Optional[str] = SchedulerOpt,
    ):
        """Limb proposals (§4.1): per frame and part the 100 most likely 2D part states
        (u, v, phi, s, f) under the silhouette likelihood, into RUN/proposals.h5
        (states T x 10 x 100 x 5, scores T x 10 x 100)."""
        from . import proposals_job
        from .runner import check_jobs, use_backend
        check_jobs(jobs)
        with use_backend(backend, scheduler):
            r = proposals_job.run_proposals(video, camera, out, background, jobs=jobs,
                                            force=force, progress=not quiet)
        typer.echo(f"wrote {r['out']}: {r['frames']} frames")
