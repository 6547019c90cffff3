"""A figure whose PNG already shows the same inputs is not drawn again; any change of what it draws redraws it."""
from types import SimpleNamespace

import numpy as np
import pytest

from irl.evaluation import figures


def _studies(med):
    ev = SimpleNamespace(med=np.asarray(med, float))
    return [SimpleNamespace(label="NID, paper protocol", scenario="syn", seen={"SMIRL": ev}, redistribution={})]


def test_same_inputs_are_not_drawn_again_and_changed_ones_are(tmp_path, monkeypatch):
    path = tmp_path / "med.png"
    figures.med_per_demo(_studies([0.3, 0.1, 0.2]), path)
    first = path.read_bytes()
    drawn = []
    monkeypatch.setattr(figures, "figure", lambda *a, **k: drawn.append(1) or pytest.fail("drawn again"))
    assert figures.med_per_demo(_studies([0.3, 0.1, 0.2]), path) == path and path.read_bytes() == first
    monkeypatch.undo()
    figures.med_per_demo(_studies([0.3, 0.1, 0.25]), path)     # one value changed: a new picture
    assert path.read_bytes() != first


def test_inputs_must_be_plain_data():
    with pytest.raises(TypeError, match="list its arrays"):
        figures._digest([object()])
    assert figures._digest([np.zeros(2)]) != figures._digest([np.zeros(2, np.float32)])
    assert figures._digest({"a": 1, "b": 2}) != figures._digest({"b": 2, "a": 1})   # order is drawn order
