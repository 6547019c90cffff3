"""Pictures of a study: learning curves, per-demonstration MED, ground truth against prediction on the map."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from roundabout_env.plotting import draw_map, figure, zoom_to


def learning_curves(studies, path: Path) -> Path:
    fig, axes = figure(1, 2, figsize=(11, 4))
    for s in studies:
        for m, h in s.histories.items():
            it = np.arange(len(h.objective))
            axes[0].plot(it, h.objective, marker=".", label=f"{s.kind} {m}")
            axes[1].semilogy(it, np.maximum(h.gap, 1e-12), marker=".", label=f"{s.kind} {m}")
    axes[0].set(xlabel="iteration", ylabel="objective (mean log-likelihood - l1)", title="SMIRL learning curve")
    axes[1].set(xlabel="iteration", ylabel="||f_demo - E[f]||_2 (normalised)", title="feature-matching gap")
    for a in axes:
        a.legend(fontsize=8)
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def med_per_demo(studies, path: Path) -> Path:
    fig, axes = figure(1, len(studies), figsize=(5.5 * len(studies), 4), squeeze=False)
    for ax, s in zip(axes[0], studies):
        for m, ev in s.seen.items():
            ax.plot(np.sort(ev.med)[::-1], marker=".", lw=1, label=f"{m} (mean {np.mean(ev.med):.3f})")
        if "without" in s.redistribution:
            ax.plot(np.sort(s.redistribution["without"].med)[::-1], ls="--", lw=1, label="SMIRL w/o re-distribution")
        ax.set(title=f"{s.kind} test ({s.scenario})", xlabel="test demonstrations (sorted)", ylabel="MED [m] (paper's)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def predictions_on_map(study, roadmap, path: Path, n: int = 4, method: str = "SMIRL") -> Path:
    ev, sf = study.seen[method], study.test
    order = np.argsort(ev.med)
    picks = order[np.linspace(0, len(order) - 1, min(n, len(order))).astype(int)]  # best to worst
    fig, axes = figure(1, len(picks), figsize=(4.5 * len(picks), 4.5), squeeze=False)
    for ax, i in zip(axes[0], picks):
        draw_map(ax, roadmap, labels=False)
        xy_s = sf.xy_samples[i]
        for k in range(0, len(xy_s), max(1, len(xy_s) // 60)):
            ax.plot(*xy_s[k].T, color="0.6", lw=0.4, alpha=0.5)
        ax.plot(*sf.xy_demo[i].T, color="k", lw=2, label="human (ground truth)")
        ax.plot(*xy_s[ev.pred_index[i]].T, color="tab:red", lw=1.5, ls="--", label=f"{method} prediction")
        demo = study.test_demos[i]
        if demo.interaction is not None:
            ax.plot(*demo.interaction.other_xy.T, color="tab:blue", lw=1.5, label="other vehicle")
        zoom_to(ax, np.r_[sf.xy_demo[i], xy_s[ev.pred_index[i]]], margin=8)
        ax.set_title(f"{demo.key}\nMED {ev.med[i]:.3f} m, ADE {ev.ade[i]:.2f} m", fontsize=8)
    axes[0][0].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path
