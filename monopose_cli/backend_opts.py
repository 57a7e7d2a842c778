"""The ``--backend`` and ``--scheduler`` options of the per-frame commands (proposals,
nbp2d, predict-moe, track, infer; :func:`monopose_cli.runner.use_backend` acts on them),
and the ``--labels`` option of nbp2d and infer (:mod:`monopose_cli.labels`)."""
from __future__ import annotations

import typer

BackendOpt = typer.Option("loky", "--backend",
                          help="Where the per-frame work runs: loky (worker processes on "
                               "this machine, --jobs of them) or dask (the workers of a "
                               "dask.distributed cluster at --scheduler; same results).")
SchedulerOpt = typer.Option(None, "--scheduler",
                            help="Address of the dask scheduler, e.g. tcp://HOST:8786 "
                                 "(with --backend dask).")
LabelsOpt = typer.Option(None, "--labels",
                         help="Labelled frames (JSON: the 15 markers' pixels of some "
                              "frames): the parts' colours are learned from them and the "
                              "2D poses keep their left and right.")
