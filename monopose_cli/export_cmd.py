"""The ``monopose export`` command: parse the options, call
:func:`monopose_cli.export_job.run_export`."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer


def register(app: typer.Typer) -> None:
    """Add the ``export`` command to ``app``."""

    @app.command()
    def export(
        run: Optional[Path] = typer.Argument(None, help="A run folder (reads RUN/track.h5, "
                                             "or RUN/moe.h5 with --stage moe) or an "
                                             "artifact file."),
        input: Optional[Path] = typer.Option(None, "--input", "-i", help="The artifact to "
                                             "export, instead of the one in RUN/."),
        stage: str = typer.Option("track", "--stage", help="track (dataset 'pose') or moe "
                                  "(a predict-moe file, dataset 'expected')."),
        bvh: Optional[Path] = typer.Option(None, "--bvh", help="Write the poses as BVH "
                                           "(centimetres, Y up, Euler degrees)."),
        csv: Optional[Path] = typer.Option(None, "--csv", help="Write the 15 markers as "
                                           "CSV (millimetres, world frame)."),
        fps: Optional[float] = typer.Option(None, "--fps", help="Frame rate [default: the "
                                            "file's fps, else its config's, else 30]."),
    ):
        """Export 3D poses for other tools: a BVH of the DeepMimic skeleton (Blender
        imports it; every marker is a joint or an End Site) and/or a CSV of the 15
        markers per frame (frame, time_s, then x, y, z in mm of each marker)."""
        from . import export_job
        path = export_job.resolve_input(run, input, stage)
        r = export_job.run_export(path, bvh, csv, stage, fps)
        for out in r["outputs"]:
            typer.echo(f"wrote {out} ({r['frames']} frames, {r['fps']:g} fps)")
