"""Map structure against FACTS.md (measured independently on the shared maps)."""
import numpy as np
import pytest

from roundabout_env.errors import DataError
from roundabout_env.roadmap import RoadMap

IDS = 30000


def _ids(chain):
    return [i - IDS for i in chain]


def test_sr_structure(real_root):
    m = RoadMap.load(real_root / "maps" / "DR_USA_Roundabout_SR.osm")
    assert len(m.lanelets) == 46 and len(m.right_of_way) == 4
    assert len(m.ring) == 12 and m.ring_length == pytest.approx(102.6, abs=0.1) and m.anticlockwise
    assert np.allclose(m.center, (990.2, 1020.6), atol=0.15)
    assert m.ring_radius == pytest.approx(16.4, abs=0.1)
    assert m.speed_limit == pytest.approx(11.176, abs=0.01)
    assert _ids(m.entries["W"]) == [14, 18, 1, 32] and _ids(m.exits["W"]) == [16, 26, 34, 21]
    assert _ids(m.entries["E"]) == [7, 39, 41, 12] and _ids(m.exits["E"]) == [42, 25, 23, 0]
    assert _ids(m.entries["S"]) == [2, 13, 35, 43] and _ids(m.exits["S"]) == [45, 40, 22, 3]
    assert _ids(m.entries["N"]) == [19, 28, 29, 27, 6] and _ids(m.exits["N"]) == [5, 44, 37, 36, 4]
    route = m.route("W", "E")
    assert route[0] == m.entries["W"][0] and route[-1] == m.exits["E"][-1]
    ref = m.reference_path(route)
    assert 170 < ref.length < 190  # outer end of the W entry to the outer end of the E exit
    assert (ref.left_width > 0.5).all() and (ref.right_width > 0.5).all()


def test_ft_merges(real_root):
    m = RoadMap.load(real_root / "maps" / "DR_USA_Roundabout_FT.osm")
    assert len(m.lanelets) == 48 and len(m.ring) == 15
    assert m.ring_length == pytest.approx(109.3, abs=0.1)
    assert len(m.entries) == 7 and len(m.exits) == 6
    merges = {(g.entry_lanelet - IDS, g.ring_lanelet - IDS): g.xy for g in m.merges}
    facts = {(16, 15): (1009.2, 984.5), (22, 26): (1031.5, 984.8), (41, 35): (1035.2, 992.4),
             (27, 39): (1028.6, 1011.0), (34, 32): (1022.4, 1016.1), (45, 32): (1022.4, 1016.1),
             (44, 36): (1003.6, 1006.8)}
    assert set(merges) == set(facts)
    for k, xy in facts.items():
        assert np.allclose(merges[k], xy, atol=0.1)


def test_bad_map_is_a_clear_error(tmp_path):
    with pytest.raises(DataError, match="map file not found"):
        RoadMap.load(tmp_path / "missing.osm")
    bad = tmp_path / "bad.osm"
    bad.write_text("this is not xml")
    with pytest.raises(DataError, match="bad.osm"):
        RoadMap.load(bad)
