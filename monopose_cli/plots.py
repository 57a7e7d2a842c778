"""Figures as PNG (matplotlib, no display)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def per_frame_errors(results: dict, path: Path, title: str) -> None:
    """Fig. 6 style: per-frame error of each method (top) and per-marker error (bottom)."""
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 7))
    for name, r in results.items():
        ax1.plot(r["per_frame_rel_mm"], lw=0.8,
                 label=f"{name}: rel {r['rel_mm']:.0f} mm, abs {r['mean_mm']:.0f} mm")
    ax1.set_xlabel("frame (all test clips and views, in order)")
    ax1.set_ylabel("pelvis-relative error (mm)")
    ax1.set_title(title)
    ax1.legend(fontsize=8)
    names = list(next(iter(results.values()))["per_marker_mm"])
    width = 0.8 / len(results)
    for i, (name, r) in enumerate(results.items()):
        ax2.bar(np.arange(len(names)) + i * width, [r["per_marker_mm"][n] for n in names],
                width, label=name)
    ax2.set_xticks(np.arange(len(names)) + 0.4 - width / 2)
    ax2.set_xticklabels(names, rotation=45, ha="right", fontsize=8)
    ax2.set_ylabel("absolute error (mm)")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def sweep_curves(rows: list[dict], path: Path, title: str) -> None:
    """Fig. 5: error vs number of experts, one curve per lambda, for theta and Gamma."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, key, label in ((axes[0], "theta_mm", "(a) E[theta|X]"),
                           (axes[1], "gamma_mm", "(b) E[Gamma|X]")):
        for lam in sorted({r["ridge"] for r in rows}):
            pts = sorted((r["experts"], r[key]) for r in rows if r["ridge"] == lam)
            ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", label=f"lambda={lam:g}")
        ax.set_xlabel("number of experts M")
        ax.set_ylabel("pelvis-relative error (mm)")
        ax.set_title(label)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
