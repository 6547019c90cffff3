"""The speed work changes no result: a short synthetic study (both protocols, NID and ID) gives the same
sample arrays, features, weights and printed tables as the code before it (``tests/identity_fixture.py``)."""
import json

import numpy as np
import pytest

from identity_fixture import FIXTURE, compute


@pytest.fixture(scope="module")
def computed():
    return compute()


@pytest.mark.parametrize("study", ["NID/station", "NID/free", "ID/station", "ID/free"])
def test_study_is_unchanged(computed, study):
    want, got = json.loads(FIXTURE.read_text())[study], computed[study]
    assert got["tables"] == want["tables"]
    assert set(got["samples"]) == set(want["samples"])
    for key, arrays in want["samples"].items():
        for name, digest in arrays.items():
            assert got["samples"][key][name]["rounded"] == digest["rounded"], f"{key} {name}"
    for what in ("test_features", "test_xy", "theta"):
        assert got[what]["rounded"] == want[what]["rounded"], what


def test_digest_sees_a_change_in_the_last_kept_digit():
    from identity_fixture import _digest
    a = np.linspace(0, 1, 50)
    assert _digest(a, 8) == _digest(a + 1e-12, 8) or _digest(a, 8) == _digest(a - 1e-12, 8)
    assert _digest(a, 8) != _digest(a + 1e-7, 8)
