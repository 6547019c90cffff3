"""Result files: written with their provenance, read back checked, and stale once their code changes."""
import json

import pytest

from irl.results import code_digest, is_stale, read_result, write_result


def test_result_round_trip_and_staleness(tmp_path):
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "a.py").write_text("x = 1\n")
    tables = {"main": {"columns": ["method", "MED"], "rows": [["SMIRL", "0.222"], ["CIOC", "0.229"]]}}
    path = write_result("demo", tables, command="smirl demo", code=["irl/results.py"], seeds=[0], out_dir=tmp_path)
    doc = read_result(path)
    assert doc["tables"]["main"]["rows"][1] == ["CIOC", "0.229"] and doc["seeds"] == [0]
    assert doc["command"] == "smirl demo" and not is_stale(doc)
    # the digest follows the content of the files it names, not their times
    before = code_digest(["pkg"], root=tmp_path)
    (tmp_path / "pkg" / "a.py").write_text("x = 2\n")
    after = code_digest(["pkg"], root=tmp_path)
    assert before != after
    assert is_stale({"code": ["pkg"], "code_digest": before}, root=tmp_path)
    assert not is_stale({"code": ["pkg"], "code_digest": after}, root=tmp_path)
    assert is_stale({"code": ["gone"], "code_digest": after}, root=tmp_path)


def test_bad_tables_and_files_are_refused(tmp_path):
    with pytest.raises(ValueError, match="row 0 has 1 cells for 2 columns"):
        write_result("bad", {"t": {"columns": ["a", "b"], "rows": [["x"]]}}, code=["irl"], out_dir=tmp_path)
    bad = tmp_path / "x.json"
    bad.write_text(json.dumps({"schema": 1, "name": "x"}))
    with pytest.raises(ValueError, match="x.json: result file without 'command'"):
        read_result(bad)
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="x.json: not a readable result file"):
        read_result(bad)
