"""`make bench`: accuracy and speed figures, printed and written to bench.json.

Not part of the tests: tests check correctness, this measures.
"""
from __future__ import annotations

import json
import platform
import time
from pathlib import Path

from . import jobs
from .config import load_config

MOCAP = Path("build/mocap.h5")


def bench_moe(action: str) -> dict:
    """Train the action's default model, then eval-moe on its test clips."""
    cfg = load_config(action)
    model = Path("build/models") / f"{action}.h5"
    train = jobs.train_moe(cfg, MOCAP, model)
    res = jobs.eval_moe(model, MOCAP, model.with_name(f"{action}_eval.png"))
    print(jobs.format_eval_table(res), flush=True)
    keep = ("mean_mm", "rel_mm", "pa_mm")
    return {"train_seconds": train["seconds"], "pairs": train["pairs"],
            "predict_frames_per_second": res["moe"]["frames_per_second"],
            **{k: {x: res[k][x] for x in keep}
               for k in ("moe", "ridge", "nearest", "moe_refined")}}


def main() -> None:
    t0 = time.perf_counter()
    jobs.build_mocap(MOCAP)
    from .render_job import render_speed
    out = {"machine": {"python": platform.python_version(), "cpus": _cpus()},
           "render": render_speed(),
           "moe": {a: bench_moe(a) for a in ("walking", "dancing")}}
    print(f"render: {out['render']['render_and_encode_fps']:.0f} frames/s at "
          f"{out['render']['width']}x{out['render']['height']} (with MJPG encoding)")
    out["seconds"] = time.perf_counter() - t0
    Path("bench.json").write_text(json.dumps(out, indent=1))
    print(json.dumps(out, indent=1))
    print("wrote bench.json")


def _cpus() -> int:
    import os
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


if __name__ == "__main__":
    main()
