"""The ``monopose eval`` command: parse the options, call
:func:`monopose_cli.eval_job.evaluate_run`."""
from __future__ import annotations

import json
from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    """Add the ``eval`` command to ``app``."""

    @app.command("eval")
    def eval_run(
        run: Path = typer.Argument(..., help="A run folder with any of nbp2d.h5, moe.h5, "
                                   "track.h5."),
        truth: Path = typer.Option(..., "--truth", "-t", help="truth.h5 (FORMATS.md) of "
                                   "the run's video, with the same frames."),
        markers: int = typer.Option(15, "--markers", help="The marker set: 15 (FORMATS.md), "
                                    "the only one supported."),
        as_json: bool = typer.Option(False, "--json", help="One JSON object on stdout."),
        video: bool = typer.Option(False, "--video", help="Also RUN/figures/"
                                   "eval_overlay.avi: the overlay on every frame."),
        figures: bool = typer.Option(True, "--figures/--no-figures",
                                     help="Write RUN/figures/eval_per_frame.png and "
                                          "eval_overlay.png."),
    ):
        """The errors of a run against the truth on the 15 markers (§7): per 3D stage
        (moe: E[Y|X], track) absolute, pelvis-relative and Procrustes millimetres; nbp2d's
        2D error in pixels. Figures: per-frame errors (Fig. 6) and an overlay of the
        projected estimate on video frames (Fig. 8)."""
        from . import eval_job
        res = eval_job.evaluate_run(run, truth, markers, figures=figures, video=video)
        if as_json:
            typer.echo(json.dumps(eval_job.json_report(res)))
        else:
            typer.echo(eval_job.format_table(res))
