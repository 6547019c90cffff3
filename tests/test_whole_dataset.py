"""``smirl compare --all-files``: every roundabout with enough demonstrations trains each kind, every other one
is unseen, whatever the roundabouts are called; the plan is said up front and the tables name each
(kind, training roundabout)."""
from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from irl.cli import main
from irl.evaluation.whole_dataset import plan_dataset
from roundabout_env.errors import DataError
from roundabout_env.synthetic import SYNTHETIC_SCENARIO, UNSEEN_SCENARIO, default_root

# names no code has seen: the plan must come from the root alone
RENAMED = {"Ring_North": SYNTHETIC_SCENARIO, "Ring_South": UNSEEN_SCENARIO}
LAST_FRAME = 1200   # the first 120 s of each recording: a third of the demonstrations, so that the test stays short


@pytest.fixture(scope="module")
def renamed_root(tmp_path_factory) -> Path:
    src, root = default_root(), tmp_path_factory.mktemp("renamed")
    (root / "maps").mkdir()
    for new, old in RENAMED.items():
        (root / "maps" / f"{new}.osm").write_bytes((src / "maps" / f"{old}.osm").read_bytes())
        lines = (src / "recorded_trackfiles" / old / "vehicle_tracks_000.csv").read_text().splitlines()
        kept = [lines[0], *(ln for ln in lines[1:] if int(ln.split(",")[1]) <= LAST_FRAME)]
        (root / "recorded_trackfiles" / new).mkdir(parents=True)
        (root / "recorded_trackfiles" / new / "vehicle_tracks_000.csv").write_text("\n".join(kept) + "\n")
    return root


class Demos:
    """A stand-in DemonstrationSet of n demonstrations (the plan reads only their count, keys and splits)."""

    def __init__(self, name: str, n: int):
        self.demos = [type("Demo", (), {"key": f"{name}/{i}", "split": "train" if i % 3 else "test"})()
                      for i in range(n)]

    def __len__(self):
        return len(self.demos)

    def split(self, name):
        return [d for d in self.demos if d.split == name]


def test_the_plan_trains_where_there_are_enough_demonstrations_and_says_so():
    counts = {("NID", "A"): 30, ("NID", "B"): 25, ("NID", "C"): 5, ("ID", "A"): 40, ("ID", "B"): 0}

    def load(name, kind):
        if name == "Highway":
            raise DataError(name, "no ring: not a roundabout")
        return Demos(name, counts.get((kind, name), 0))

    plan = plan_dataset(["A", "B", "C", "Highway"], ["NID", "ID"], load, min_demonstrations=20)
    assert [(t.kind, t.scenario, sorted(t.unseen)) for t in plan.trained] == [
        ("NID", "A", ["B", "C"]), ("NID", "B", ["A", "C"]), ("ID", "A", [])]
    assert plan.to_sample() == {"NID": 60, "ID": 40}      # each demonstration once, whatever its roles
    assert set(plan.skipped) == {"NID:Highway", "ID:Highway", "ID:B", "ID:C"}
    text = plan.describe(("station", "free"), (0, 1, 2), ("SMIRL",))
    assert text.startswith("Whole dataset: 3 (kind, training roundabout) × 2 protocol(s) (station, free) × 3 seed(s)")
    assert "= 18 studies of SMIRL" in text
    assert "trained on B (" in text and "too few to train on (only unseen): C" in text
    with pytest.raises(ValueError, match="no roundabout has 50 demonstrations of NID or ID"):
        plan_dataset(["A", "B", "C"], ["NID", "ID"], load, min_demonstrations=50)


def test_all_files_trains_on_every_roundabout_of_a_root_with_new_names(renamed_root, tmp_path, capsys):
    out = tmp_path / "all"
    code = main(["compare", "--data-root", str(renamed_root), "--all-files", "--min-demos", "6", "--kinds", "NID",
                 "--protocols", "station", "--methods", "SMIRL", "--quiet", "--out", str(out),
                 "--set", "redistribution.n_samples=60", "--set", "sampler.speed.n_local=1"])
    stdout = capsys.readouterr().out
    assert code == 0
    assert stdout.startswith("Whole dataset: 2 (kind, training roundabout) × 1 protocol(s) (station) × 1 seed(s)")
    result = json.loads((out / "results.json").read_text())
    assert [(p["kind"], p["scenario"], list(p["unseen"])) for p in result["plan"]["trained"]] == [
        ("NID", "Ring_North", ["Ring_South"]), ("NID", "Ring_South", ["Ring_North"])]
    studies = {s["scenario"]: s for s in result["studies"]}
    assert set(studies) == set(RENAMED) and all(s["kind"] == "NID" for s in studies.values())
    for name, other in (("Ring_North", "Ring_South"), ("Ring_South", "Ring_North")):
        assert list(studies[name]["unseen"]) == [other]
        assert Path(studies[name]["reward_files"]["SMIRL"]).name == f"reward_NID_{name}_station_SMIRL.json"
        assert (out / f"predictions_NID_{name}_station.png").is_file()
        assert (out / f"learning_curves_NID_{name}.png").is_file()
    md = (out / "tables.md").read_text()
    assert "## NID trained on Ring_North" in md and "## NID trained on Ring_South" in md
    # the matrix: one row per training roundabout, its own test split marked, mean ± std over the demonstrations
    rows = {r.split(" | ")[0].lstrip("| "): r.split(" | ") for r in md.splitlines()
            if re.match(r"\| Ring_\w+ \(\d+\) \|", r)}
    assert set(rows) == {f"{n} ({studies[n]['counts']['train']})" for n in RENAMED}
    north = rows[f"Ring_North ({studies['Ring_North']['counts']['train']})"]
    assert north[3].endswith("(test)") and not north[4].endswith("(test)")
    med = studies["Ring_North"]["unseen"]["Ring_South"]["SMIRL"]["summary"]["med"]
    assert north[4] == f"{med['mean']:.3g} ± {med['std']:.2g}"


def _study(scenario: str, other: str, med_seen: float, med_unseen: float):
    """A StudyResult with made-up evaluations: the matrix reads each one's per-demonstration MED and log-lik."""
    from types import SimpleNamespace

    import numpy as np

    from irl.evaluation.experiments import StudyResult
    def ev(med):
        return SimpleNamespace(med=np.array([med - 0.1, med + 0.1]), log_likelihood=np.array([-1.0, -3.0]))
    return StudyResult("NID", scenario, ("a_lon",), {"train": 7, "test": 2}, seen={"SMIRL": ev(med_seen)},
                       unseen={other: {"SMIRL": ev(med_unseen)}})


def test_the_matrix_gives_mean_and_std_over_seeds():
    from irl.evaluation.whole_dataset import matrix_table
    runs = {0: [_study("A", "B", 0.2, 0.5), _study("B", "A", 0.3, 0.6)],
            1: [_study("A", "B", 0.4, 0.7), _study("B", "A", 0.3, 0.8)]}
    text = matrix_table("NID", runs, {"A": 9, "B": 9})
    assert "mean ± std over seeds 0, 1" in text
    assert "| A (7) | paper protocol | SMIRL | 0.3 ± 0.1 (test) | 0.6 ± 0.1 | -2 ± 0 (test) | -2 ± 0 |" in text
    assert "| B (7) | paper protocol | SMIRL | 0.7 ± 0.1 | 0.3 ± 0 (test) |" in text

def test_all_files_refuses_a_chosen_seen_roundabout(capsys):
    assert main(["compare", "--all-files", "--seen-nid", SYNTHETIC_SCENARIO, "--quiet"]) == 2
    assert "--all-files trains on every roundabout" in capsys.readouterr().err


def test_a_root_without_the_papers_roundabouts_points_to_all_files(renamed_root, capsys):
    assert main(["compare", "--data-root", str(renamed_root), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "--all-files" in err and "DR_USA_Roundabout_SR" in err
