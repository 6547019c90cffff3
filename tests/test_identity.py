"""Results stay as they were: a short synthetic study (both protocols, NID and ID) gives the tables, weights, test
features and sample arrays of the fixture within tolerances that hold on any x86-64 CPU
(``tests/identity_fixture.py``; docs/bit-identity.md). The detector holds when the recordings' positions move by a
few ulps, and fails when a sampler constant moves by 1 %."""
import json
import os

import pytest

from identity_fixture import FIXTURE, STUDIES, bit_changes, changes, compute, table_changes

PERTURBED = ("NID/station", "ID/free")   # both kinds and both protocols, at half the cost of all four


@pytest.fixture(scope="module")
def fixture():
    return json.loads(FIXTURE.read_text())


@pytest.fixture(scope="module")
def computed():
    return compute()


@pytest.mark.parametrize("study", STUDIES)
def test_study_is_unchanged(computed, fixture, study):
    bad = changes(fixture[study], computed[study])
    assert not bad, "\n".join(bad[:20])


@pytest.mark.skipif(os.environ.get("SMIRL_BIT_IDENTITY") != "1",
                    reason="bit identity holds only on the machine that wrote the fixture: set SMIRL_BIT_IDENTITY=1 "
                           "to check it there (docs/bit-identity.md)")
@pytest.mark.parametrize("study", STUDIES)
def test_study_is_unchanged_to_the_bit(computed, fixture, study):
    bad = bit_changes(fixture[study], computed[study])
    assert not bad, "\n".join(bad[:20])


def test_detector_holds_when_positions_move_by_a_few_ulps(computed, fixture):
    perturbed = compute(PERTURBED, perturb_ulps=4)
    for study in PERTURBED:
        moved = bit_changes(computed[study], perturbed[study])
        assert len(moved) > len(computed[study]["exact"]) // 2, f"{study}: the perturbation changed too few bits"
        bad = changes(fixture[study], perturbed[study])
        assert not bad, f"{study} on perturbed positions:\n" + "\n".join(bad[:20])


def test_detector_fails_when_a_sampler_constant_moves_by_one_percent(fixture):
    from irl.sampler import SamplerConfig
    dv_knot = SamplerConfig().speed.dv_knot   # the half range of every local sample's knot speeds
    changed = compute(("NID/station",), sampler_overrides={"speed": {"dv_knot": dv_knot * 1.01}})["NID/station"]
    bad = changes(fixture["NID/station"], changed)
    assert any(" speed " in b or " speed statistics" in b for b in bad), "\n".join(bad[:20])
    assert any(b.startswith("theta") for b in bad)


def test_tables_compare_within_one_unit_of_the_last_printed_digit():
    want = "| SMIRL | 0.645 ± 0.21 | 33 | -14.93 | 1.5e-05 |"
    assert table_changes(want, want.replace("0.645", "0.646").replace("-14.93", "-14.92")) == []
    assert table_changes(want, want.replace("1.5e-05", "1.6e-05")) == []
    assert table_changes("| 1 |", "| 0.999 |") == []   # the unit of either printing
    assert len(table_changes(want, want.replace("0.645", "0.647"))) == 1
    assert len(table_changes(want, want.replace("33", "35"))) == 1
    assert len(table_changes(want, want.replace("SMIRL", "GCL"))) == 1
    assert table_changes(want, want + " 2 |") == ["tables: 5 numbers became 6"]
