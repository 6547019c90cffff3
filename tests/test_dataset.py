import numpy as np
import pytest

from roundabout_env.dataset import InteractionDataset, read_tracks
from roundabout_env.errors import DataError

HEADER = "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width\n"


def _root(tmp_path, csv_text, name="S"):
    (tmp_path / "maps").mkdir()
    (tmp_path / "maps" / f"{name}.osm").write_text("<osm/>")
    d = tmp_path / "recorded_trackfiles" / name
    d.mkdir(parents=True)
    (d / "vehicle_tracks_000.csv").write_text(csv_text)
    (d / "pedestrian_tracks_000.csv").write_text("track_id,frame_id\n")
    return tmp_path


def test_reads_tracks_sorted_with_si_arrays(tmp_path):
    rows = [f"{tid},{f},{f * 100},car,{x:.3f},0.0,1.0,0.0,0.0,4.5,1.8\n"
            for tid, frames in ((2, range(1, 4)), (1, range(5, 9))) for f, x in zip(frames, range(10))]
    root = _root(tmp_path, HEADER + "".join(rows))
    ds = InteractionDataset(root)
    assert ds.scenarios == ["S"]
    assert [f.index for f in ds.track_files("S")] == [0]
    assert len(ds.pedestrian_files("S")) == 1
    tracks = read_tracks(ds.track_files("S")[0].path)
    assert [t.track_id for t in tracks] == [1, 2]
    t = tracks[0]
    assert t.xy.shape == (4, 2) and t.frames.tolist() == [5, 6, 7, 8]
    assert np.allclose(t.t, [0.5, 0.6, 0.7, 0.8])
    assert (t.length, t.width, t.agent_type) == (4.5, 1.8, "car")


def test_missing_root_and_unknown_scenario(tmp_path):
    with pytest.raises(DataError, match="does not exist"):
        InteractionDataset(tmp_path / "nope")
    with pytest.raises(DataError, match="not an INTERACTION dataset root"):
        InteractionDataset(tmp_path)
    root = _root(tmp_path, HEADER)
    with pytest.raises(DataError, match="unknown scenario 'X'"):
        InteractionDataset(root).track_files("X")


def test_missing_column_names_file(tmp_path):
    root = _root(tmp_path, "track_id,frame_id,x,y\n1,1,0,0\n")
    path = InteractionDataset(root).track_files("S")[0].path
    with pytest.raises(DataError, match=r"vehicle_tracks_000.csv: missing columns .*timestamp_ms"):
        read_tracks(path)


def test_non_numeric_cell_names_file_and_row(tmp_path):
    body = "1,1,100,car,0.0,0.0,0,0,0,4,2\n1,2,200,car,abc,0.0,0,0,0,4,2\n"
    root = _root(tmp_path, HEADER + body)
    path = InteractionDataset(root).track_files("S")[0].path
    with pytest.raises(DataError, match=r"row 3: column 'x' has a non-numeric or empty value 'abc'"):
        read_tracks(path)


def test_pedestrian_file_refused(tmp_path):
    root = _root(tmp_path, HEADER)
    ped = InteractionDataset(root).pedestrian_files("S")[0]
    with pytest.raises(DataError, match="pedestrian"):
        read_tracks(ped)


def test_real_counts(real_root):
    ds = InteractionDataset(real_root)
    for scen, files, tracks in (("DR_USA_Roundabout_SR", 10, 945),):
        tfs = ds.track_files(scen)
        assert len(tfs) == files
        assert sum(len(read_tracks(f.path)) for f in tfs) == tracks
