"""save_figure(tight=True) lays a figure out as fig.tight_layout() does, without leaving a layout engine that
makes savefig draw the figure a second time; the PNG shows the same pixels."""
import numpy as np
from PIL import Image

from roundabout_env.plotting import figure, save_figure


def _drawn():
    fig, axes = figure(2, 3, figsize=(9, 5), squeeze=False)
    for k, ax in enumerate(axes.ravel()):
        ax.plot(np.arange(10) * 10.0 ** k, label=f"line {k}")
        ax.set(title=f"panel {k}\nsecond line", xlabel="x [m]", ylabel="a long y label [m/s]")
        ax.legend(fontsize=7)
    return fig


def test_tight_save_is_tight_layout_with_one_draw(tmp_path, monkeypatch):
    ref = _drawn()
    ref.tight_layout()
    ref_pars = vars(ref.subplotpars).copy()
    save_figure(ref, tmp_path / "ref.png", dpi=50)

    fig = _drawn()
    draws = []
    draw = type(fig).draw
    monkeypatch.setattr(type(fig), "draw", lambda self, r: draws.append(1) or draw(self, r))
    save_figure(fig, tmp_path / "fig.png", dpi=50, tight=True)
    assert fig.get_layout_engine() is None and len(draws) == 1
    pars = vars(fig.subplotpars)
    assert {k: pars[k] for k in ("left", "right", "top", "bottom", "wspace", "hspace")} == \
           {k: ref_pars[k] for k in ("left", "right", "top", "bottom", "wspace", "hspace")}
    assert (np.asarray(Image.open(tmp_path / "fig.png")) == np.asarray(Image.open(tmp_path / "ref.png"))).all()
