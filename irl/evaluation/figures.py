"""Pictures of a study: learning curves, per-demonstration MED, ground truth against prediction on the map."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from roundabout_env.plotting import draw_map, figure, save_figure, zoom_to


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
    save_figure(fig, path, dpi=110)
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
    save_figure(fig, path, dpi=110)
    return path


def predictions_on_map(study, roadmap, path: Path, n: int = 4, method: str = "SMIRL") -> Path:
    """Best to worst test demonstrations: paths on the map (top) and speed over time (bottom)."""
    from roundabout_env.kinematics import DT, kinematics
    ev, sf = study.seen[method], study.test
    order = np.argsort(ev.med)
    picks = order[np.linspace(0, len(order) - 1, min(n, len(order))).astype(int)]
    fig, axes = figure(2, len(picks), figsize=(4.5 * len(picks), 7.5), squeeze=False,
                       gridspec_kw={"height_ratios": [1.4, 1]})
    for col, i in enumerate(picks):
        ax, sp = axes[0][col], axes[1][col]
        draw_map(ax, roadmap, labels=False)
        xy_s, pred = sf.xy_samples[i], ev.pred_index[i]
        t = np.arange(sf.xy_demo[i].shape[0]) * DT
        for k in range(0, len(xy_s), max(1, len(xy_s) // 60)):
            ax.plot(*xy_s[k].T, color="0.6", lw=0.4, alpha=0.5)
            sp.plot(t, kinematics(xy_s[k]).speed, color="0.7", lw=0.4, alpha=0.5)
        ax.plot(*sf.xy_demo[i].T, color="k", lw=2, label="human (ground truth)")
        ax.plot(*xy_s[pred].T, color="tab:red", lw=1.5, ls="--", label=f"{method} prediction")
        sp.plot(t, kinematics(sf.xy_demo[i]).speed, color="k", lw=2)
        sp.plot(t, kinematics(xy_s[pred]).speed, color="tab:red", lw=1.5, ls="--")
        demo = study.test_demos[i]
        if demo.interaction is not None:
            ax.plot(*demo.interaction.other_xy.T, color="tab:blue", lw=1.5, label="other vehicle")
            ax.scatter(*demo.interaction.conflict_xy, marker="o", s=50, facecolor="none", edgecolor="tab:orange")
        zoom_to(ax, np.r_[sf.xy_demo[i], xy_s[pred]], margin=8)
        ax.set_title(f"{demo.key}\nMED {ev.med[i]:.3f} m, ADE {ev.ade[i]:.2f} m", fontsize=8)
        sp.set(xlabel="t [s]", ylabel="speed [m/s]")
        sp.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    save_figure(fig, path, dpi=100)
    return path
