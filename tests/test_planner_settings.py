"""The settings of benchmarks/bench_planner_settings.py: typed PlannerConfig overrides, bad ones refused by name."""
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from bench_planner_settings import DEFAULT_SETTINGS, parse_setting  # noqa: E402


def test_a_setting_is_typed_overrides_of_the_planner_config():
    assert parse_setting("default") == {}
    assert parse_setting("a_lat_styles=1.8,3 horizon=50 max_offset=2 cost_to_go=false") == {
        "a_lat_styles": (1.8, 3.0), "horizon": 50, "max_offset": 2.0, "cost_to_go": False}
    assert all(isinstance(parse_setting(s), dict) for s in DEFAULT_SETTINGS.split(";"))


@pytest.mark.parametrize("text, named", [("nope=1", "nope=1"), ("horizon=", "horizon="), ("horizon=x", "horizon=x"),
                                         ("max_offset=-1", "max_offset")])
def test_a_bad_setting_is_one_message_naming_it(text, named):
    with pytest.raises(SystemExit, match=named):
        parse_setting(text)
