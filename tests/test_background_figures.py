"""Figures drawn in forked processes are the figures drawn here: same paths in the order given, same pixels,
a figure that fails fails the wait, and closing early releases what the fork needed."""
import gc
import multiprocessing
import sys

import numpy as np
import pytest
from PIL import Image

from irl.evaluation.figures import BackgroundFigures
from roundabout_env.plotting import figure, save_figure


def _curve(path, k):
    fig, ax = figure(1, 1, figsize=(3, 2))
    ax.plot(np.arange(10), np.sin(np.arange(10) * k), label=f"k={k}")
    ax.legend()
    return save_figure(fig, path, dpi=60, tight=True)


def _broken(path):
    raise ValueError(f"cannot draw {path.name}")


fork_only = pytest.mark.skipif(multiprocessing.get_start_method() != "fork",
                               reason="the figures are drawn in forked processes only where fork is the start method")


@pytest.fixture(autouse=True)
def _no_ray(monkeypatch):   # an imported ray (another test file) makes BackgroundFigures draw in this process
    monkeypatch.delitem(sys.modules, "ray", raising=False)


def _pixels(path):
    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))


@fork_only
def test_background_figures_match_the_ones_drawn_here(tmp_path):
    jobs = lambda d: [(_curve, (tmp_path / d / f"c{k}.png", k)) for k in (1, 2, 3)]
    for d in ("here", "forked"):
        (tmp_path / d).mkdir()
    here = BackgroundFigures(jobs("here"), workers=1).wait()
    drawing = BackgroundFigures(jobs("forked"), workers=2)
    assert drawing.pool is not None
    forked = drawing.wait()
    assert [p.name for p in forked] == ["c1.png", "c2.png", "c3.png"] == [p.name for p in here]
    for a, b in zip(here, forked):
        assert np.array_equal(_pixels(a), _pixels(b))


@fork_only
def test_a_failing_figure_fails_the_wait(tmp_path):
    drawing = BackgroundFigures([(_curve, (tmp_path / "ok.png", 1)), (_broken, (tmp_path / "bad.png",))], workers=2)
    with pytest.raises(ValueError, match="cannot draw bad.png"):
        drawing.wait()


@fork_only
def test_leaving_the_block_without_waiting_stops_the_pool_and_unfreezes(tmp_path):
    frozen = gc.get_freeze_count()
    with pytest.raises(RuntimeError, match="tables failed"):
        with BackgroundFigures([(_curve, (tmp_path / f"c{k}.png", k)) for k in (1, 2)], workers=2) as drawing:
            assert gc.get_freeze_count() > frozen
            raise RuntimeError("tables failed")
    assert drawing.pool is None and gc.get_freeze_count() == frozen
