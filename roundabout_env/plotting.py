"""Drawing maps and trajectories with matplotlib (headless: the Agg backend)."""
from __future__ import annotations

import numpy as np


def figure(*args, **kwargs):
    """``plt.subplots`` without pyplot: a Figure on its own Agg canvas, freed with its last reference (no
    figure manager to close). Arguments as ``Figure.subplots``; ``figsize`` goes to the Figure."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=kwargs.pop("figsize", None))
    FigureCanvasAgg(fig)
    return fig, fig.subplots(*args, **kwargs)


PNG_COMPRESS_LEVEL = 3   # zlib: PIL's default 6 took 80 ms a map figure, 3 takes 50 ms (same pixels, +-10 % bytes)


def save_figure(fig, path, dpi: int = 110, tight: bool = False, **savefig_kwargs):
    """Write a figure atomically (a killed run never leaves a half-written picture). ``tight`` lays it out as
    ``fig.tight_layout()`` would, but leaves no layout engine on the figure: ``tight_layout()`` leaves a
    placeholder one, and with any engine set ``savefig`` draws the whole figure once more before drawing it.
    ``rect=None`` as in ``tight_layout()``: the engine's default rect (0, 0, 1, 1) would measure every axes'
    extents a second time for the same result."""
    from matplotlib.layout_engine import TightLayoutEngine
    from roundabout_env.cache import atomic_path
    if tight:
        TightLayoutEngine(rect=None).execute(fig)
    with atomic_path(path) as tmp:
        if str(path).lower().endswith(".png"):
            savefig_kwargs.setdefault("pil_kwargs", {"compress_level": PNG_COMPRESS_LEVEL})
        fig.savefig(tmp, dpi=dpi, **savefig_kwargs)
    return path


def draw_map(ax, roadmap, labels: bool = True, color: str = "0.55"):
    """Lanelet bounds, the ring shaded, arm labels at their outer ends."""
    from matplotlib.collections import LineCollection, PolyCollection
    ring = set(roadmap.ring)
    lanes = list(roadmap.lanelets.values())
    # two collections, not three artists per lanelet: a figure of four maps drew (and laid out) 3000 lines
    ax.add_collection(PolyCollection([lane.polygon for lane in lanes], linewidths=0, zorder=0,
                                     facecolors=["#e9eef2" if lane.id not in ring else "#dde6ee" for lane in lanes]))
    ax.add_collection(LineCollection([b for lane in lanes for b in (lane.left, lane.right)], colors=color,
                                     linewidths=0.6, zorder=1))
    ax.autoscale_view()
    if labels:
        for arms, end, tag in ((roadmap.entries, 0, "in"), (roadmap.exits, -1, "out")):
            for name, chain in arms.items():
                lane = roadmap.lanelets[chain[end]]
                p = lane.centerline[end]
                ax.annotate(f"{name} {tag}", p, fontsize=7, color="0.3", ha="center", va="center")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    return ax


def zoom_to(ax, xy: np.ndarray, margin: float = 10.0):
    xy = np.asarray(xy).reshape(-1, 2)
    xy = xy[np.isfinite(xy).all(1)]
    lo, hi = xy.min(0) - margin, xy.max(0) + margin
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
