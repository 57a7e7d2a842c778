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


def _sequence(clip: str, loops: int) -> Path:
    """A rendered test sequence under build/bench/ (made once)."""
    from .render_job import render_sequence
    out = Path("build/bench") / f"{clip.replace('/', '_')}_x{loops}"
    if not (out / "truth.h5").is_file():
        render_sequence(clip, out, loops=loops)
    return out


def bench_pipeline(action: str, clip: str, loops: int) -> dict:
    """``infer`` end to end on a rendered test clip (every stage recomputed), then
    ``eval``: per-stage frames/s and the accuracy table."""
    from .eval_job import evaluate_run
    from .infer_job import run_infer
    seq = _sequence(clip, loops)
    run = Path("build/bench") / f"run_{action}"
    r = run_infer(seq / "video.avi", seq / "camera.json", seq / "background.png",
                  load_config(action), run, Path("build/models"), MOCAP, -1, True, False)
    ev = evaluate_run(run, seq / "truth.h5", figures=True)
    n = r["frames"]
    keep = ("mean_mm", "rel_mm", "pa_mm")
    res = {"sequence": str(seq), "frames": n,
           "stage_frames_per_second": {k: n / v for k, v in r["seconds"].items()},
           "end_to_end_frames_per_second": n / r["total_seconds"],
           "nbp2d_px": ev["nbp2d"]["mean_px"],
           **{k: {x: ev[k][x] for x in keep} for k in ("moe", "track")}}
    print(f"{action}: {n} frames, " + ", ".join(
        f"{k} {v:.2f}" for k, v in res["stage_frames_per_second"].items()) +
        f" frames/s; end to end {res['end_to_end_frames_per_second']:.2f} frames/s; 2D "
        f"{res['nbp2d_px']:.1f} px; MoE {res['moe']['mean_mm']:.1f} mm, track "
        f"{res['track']['mean_mm']:.1f} mm", flush=True)
    return res


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def bench_parallel(action: str = "walking", clip: str = "walker/turn_left1") -> dict:
    """The 1-job vs 2-job speed-up of proposals and nbp2d (38 frames), and how proposals
    and track grow with 1x, 2x and 4x the frames."""
    from .infer_job import ensure_models
    from .moe_job import run_predict_moe
    from .nbp2d_job import run_nbp2d
    from .proposals_job import run_proposals
    from .track_job import run_track
    cfg = load_config(action)
    moe_path, limbs_path = ensure_models(cfg, Path("build/models"), MOCAP)
    seq = _sequence(clip, 1)
    speed = {}
    for stage in ("proposals", "nbp2d"):
        t = {}
        for n_jobs in (1, 2):
            run = Path("build/bench") / f"par_{n_jobs}"
            if stage == "proposals":
                t[n_jobs] = _timed(lambda: run_proposals(seq / "video.avi", seq / "camera.json",
                                                         run, seq / "background.png",
                                                         jobs=n_jobs, force=True,
                                                         progress=False))
            else:
                t[n_jobs] = _timed(lambda: run_nbp2d(run, limbs_path, cfg.nbp2d, n_jobs, True,
                                                     False))
        speed[stage] = {"seconds_1_job": t[1], "seconds_2_jobs": t[2],
                        "speed_up": t[1] / t[2]}
        print(f"{stage}: 1 job {t[1]:.1f} s, 2 jobs {t[2]:.1f} s, speed-up "
              f"{t[1] / t[2]:.2f}x", flush=True)
    scaling = {}
    for loops in (1, 2, 4):
        s = _sequence(clip, loops)
        run = Path("build/bench") / f"scale_{loops}"
        tp = _timed(lambda: run_proposals(s / "video.avi", s / "camera.json", run,
                                          s / "background.png", force=True, progress=False))
        row = {"proposals_seconds": tp}
        if loops <= 2:   # nbp2d is per frame like proposals; its time is linear by design
            row["nbp2d_seconds"] = _timed(lambda: run_nbp2d(run, limbs_path, cfg.nbp2d, -1,
                                                            True, False))
            run_predict_moe(run, moe_path, cfg.predict, -1, True, False)
            row["track_seconds"] = _timed(lambda: run_track(run, moe_path, cfg.track,
                                                            cfg.chamfer, -1, True, False))
        scaling[f"{loops}x"] = {"frames": 38 * loops, **row}
        print(f"{38 * loops} frames: " + ", ".join(f"{k} {v:.1f}" for k, v in row.items()),
              flush=True)
    return {"jobs": speed, "scaling": scaling}


def main() -> None:
    t0 = time.perf_counter()
    jobs.build_mocap(MOCAP)
    from .render_job import render_speed
    out = {"machine": {"python": platform.python_version(), "cpus": _cpus()},
           "render": render_speed(),
           "moe": {a: bench_moe(a) for a in ("walking", "dancing")}}
    print(f"render: {out['render']['render_and_encode_fps']:.0f} frames/s at "
          f"{out['render']['width']}x{out['render']['height']} (with MJPG encoding)")
    out["pipeline"] = {"walking": bench_pipeline("walking", "walker/turn_left1", 2),
                       "dancing": bench_pipeline("dancing", "humanoid3d_dance_b", 1)}
    out["parallel"] = bench_parallel()
    out["seconds"] = time.perf_counter() - t0
    Path("bench.json").write_text(json.dumps(out, indent=1))
    print(json.dumps(out, indent=1))
    print("wrote bench.json")


def _cpus() -> int:
    import os
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


if __name__ == "__main__":
    main()
