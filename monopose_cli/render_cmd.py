"""The ``monopose render`` command: parse the options, call
:func:`monopose_cli.render_job.render_sequence`."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from stages.errors import InputError


def parse_rgb(text: str, option: str) -> tuple[int, int, int]:
    """``"R,G,B"`` (0..255 each) -> a tuple, or a one-line error naming the option."""
    try:
        rgb = tuple(int(v) for v in text.split(","))
    except ValueError:
        rgb = ()
    if len(rgb) != 3 or not all(0 <= c <= 255 for c in rgb):
        raise InputError(f"{option}: expected R,G,B with each 0..255, got '{text}'")
    return rgb


def register(app: typer.Typer) -> None:
    """Add the ``render`` command to ``app``."""

    @app.command()
    def render(
        clip: str = typer.Option(..., "--clip", help="An embedded clip (e.g. "
                                 "walker/turn_left1) or a DeepMimic clip file."),
        out: Path = typer.Option(..., "--out", "-o", help="The sequence folder to write, "
                                 "e.g. data/NAME/ (a previous render there is replaced)."),
        camera: Optional[Path] = typer.Option(None, "--camera", help="A camera file "
                                              "(FORMATS.md); default: placed with "
                                              "--azimuth/--elevation/--distance."),
        azimuth: Optional[float] = typer.Option(None, "--azimuth", help="Degrees about "
                                                "world +Y from the clip's walking direction: "
                                                "0 frontal, 90 the walker's left side "
                                                "[default: 45]."),
        elevation: Optional[float] = typer.Option(None, "--elevation",
                                                  help="Degrees above the horizon "
                                                       "[default: 10]."),
        distance: Optional[float] = typer.Option(None, "--distance", help="Metres from the "
                                                 "clip's mean root position [default: 5]."),
        size: Optional[str] = typer.Option(None, "--size", help="WIDTHxHEIGHT of the default "
                                           "camera [default: 640x480]; focal 600 px per "
                                           "480 rows."),
        fps: Optional[float] = typer.Option(None, "--fps", help="Resample the clip to this "
                                            "frame rate (slerp) [default: the clip's]."),
        loops: int = typer.Option(1, "--loops", help="Repeat the clip, continuing its "
                                  "root motion."),
        seed: int = typer.Option(0, "--seed", help="Same seed, same video."),
        shirt: str = typer.Option("180,45,40", "--shirt", help="Shirt colour R,G,B."),
        trousers: str = typer.Option("40,55,105", "--trousers", help="Trousers colour R,G,B."),
        skin: str = typer.Option("225,175,140", "--skin", help="Skin colour R,G,B."),
        noise_sigma: float = typer.Option(2.0, "--noise-sigma", help="Sensor noise, grey "
                                          "levels."),
        blur_sigma: float = typer.Option(0.6, "--blur-sigma", help="Optics blur, pixels."),
        illumination: bool = typer.Option(False, "--illumination/--no-illumination",
                                          help="Slow illumination change."),
        distractors: bool = typer.Option(False, "--distractors/--no-distractors",
                                         help="Moving objects behind the person."),
        clutter: bool = typer.Option(True, "--clutter/--no-clutter",
                                     help="Furniture and wall items."),
        jpeg_quality: int = typer.Option(95, "--jpeg-quality", help="MJPG quality 1..100."),
        body: str = typer.Option("cylinders", "--body", help="The person's shape: "
                                 "cylinders (the body model's) or capsules (a sphere on "
                                 "either end of each)."),
        girth: float = typer.Option(1.0, "--girth", help="The body's radii times this "
                                    "(0.5..2)."),
        shadow: float = typer.Option(0.0, "--shadow", help="Darkening of the person's "
                                     "shadow on the floor, 0 (none) .. 1."),
    ):
        """Render a mocap clip into a sequence folder: video.avi (MJPG), background.png,
        camera.json and truth.h5 (markers, markers2d, visible, the 2D states X, the
        view of each frame, the poses)."""
        from stages.render import RenderConfig

        from . import render_job
        config = RenderConfig(shirt=parse_rgb(shirt, "--shirt"),
                              trousers=parse_rgb(trousers, "--trousers"),
                              skin=parse_rgb(skin, "--skin"), noise_sigma=noise_sigma,
                              blur_sigma=blur_sigma, illumination=illumination,
                              distractors=distractors, clutter=clutter, seed=seed,
                              jpeg_quality=jpeg_quality, body=body, girth=girth,
                              shadow=shadow)
        r = render_job.render_sequence(clip, out, config, camera_file=camera,
                                       azimuth=azimuth, elevation=elevation,
                                       distance=distance, size=render_job.parse_size(size),
                                       fps=fps, loops=loops)
        typer.echo(f"wrote {r['out']}: {r['frames']} frames of {r['width']}x{r['height']} "
                   f"at {r['fps']:g} fps ({', '.join(render_job.SEQUENCE_FILES)}); "
                   f"{100 * r['visible']:.0f}% of markers visible; rendered at "
                   f"{r['render_fps']:.0f} frames/s")
