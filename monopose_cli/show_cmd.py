"""The ``monopose show`` command: parse the options, call
:func:`monopose_cli.show_job.show_frame`."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer


def register(app: typer.Typer) -> None:
    """Add the ``show`` command to ``app``."""

    @app.command()
    def show(run: Path = typer.Argument(..., help="A run folder (of infer, or of the "
                                        "stages one by one)."),
             frame: int = typer.Option(..., "--frame", "-f", help="The frame to show "
                                       "(0-based)."),
             out: Optional[Path] = typer.Option(None, "--out", "-o",
                                                help="The PNG to write (default "
                                                     "RUN/figures/show_NNNNN.png).")):
        """One frame of a run at a glance: the video frame with the 2D beliefs of
        RUN/nbp2d.h5 (100 samples per part, thin) and the 3D pose of RUN/track.h5 (else
        RUN/moe.h5) projected with the run's camera (thick), beside the same 3D pose in
        the world (metres, Y up)."""
        from .show_job import show_frame
        r = show_frame(run, frame, out)
        drew = [x for x, ok in (("2D beliefs", r["beliefs"]),
                                (f"3D {r['pose']}", r["pose"])) if ok]
        typer.echo(f"wrote {r['out']} (frame {frame}: {', '.join(drew)})")
