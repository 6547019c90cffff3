"""The episode cache: the environment's episodes of a scenario (demonstrations or whole drives of one split),
stored as one content-keyed entry, so that a warm ``gymnasium.make`` reads one file instead of loading the
scenario's tracks and matches and extracting the episodes again (FT's ID pairs: seconds, every worker).

An entry is a :func:`roundabout_env.cache.save_entry` archive in ``$SMIRL_CACHE/episodes``: the episodes'
arrays concatenated (offsets from their lengths), their names, routes and labels in the JSON meta. Its key
is the data files' content (a digest of each track file and of the map, as the matches' entries are keyed:
a same-size edit that keeps the modification time is still another key), the selection (kind, split) and
the code version (a digest of the modules that load, match and select): a change to any of them is another
key, and the entry is recomputed.
"""
from __future__ import annotations

import json
from typing import Callable

import numpy as np

from irl.data.demonstrations import Demonstration, Interaction
from roundabout_env.cache import cache_dir, file_digest, key_of, load_entry, save_entry
from roundabout_env.dataset import InteractionDataset
from roundabout_env.episode import Agents
from roundabout_env.reference import ReferencePath

VERSION = 1
# the code an entry's episodes depend on: reading, matching, kinematics, routes, selection (and this format)
CODE = ("irl/data", "roundabout_env/dataset.py", "roundabout_env/tracks.py", "roundabout_env/kinematics.py",
        "roundabout_env/matching.py", "roundabout_env/scenario.py", "roundabout_env/roadmap.py",
        "roundabout_env/lanelets.py", "roundabout_env/reference.py", "roundabout_env/geometry.py",
        "roundabout_env/kernels.py", "roundabout_env/episode.py")


def entry_key(ds: InteractionDataset, scenario: str, selection: dict) -> str:
    from irl.results import code_digest
    files = [(tf.path.name, file_digest(tf.path)) for tf in ds.track_files(scenario)]
    return key_of({"version": VERSION, "scenario": scenario, "selection": selection, "files": files,
                   "map": file_digest(ds.map_path(scenario)), "code": code_digest(CODE)})


def cached_episodes(ds: InteractionDataset, scenario: str, selection: dict,
                    compute: Callable[[], list[Demonstration]]) -> list[Demonstration]:
    """The episodes ``compute()`` returns for ``selection`` (a dict naming them, e.g. kind and split), read from
    the cache when an entry of this key is there, else computed and stored."""
    key = entry_key(ds, scenario, selection)
    tag = "_".join(str(v) for v in selection.values())
    path = cache_dir("episodes") / f"{scenario}_{tag}_{key}.npz"
    entry = load_entry(path, key, VERSION, _validate)
    if entry is not None:
        return unpack(*entry)
    episodes = compute()
    save_entry(path, key, VERSION, *pack(episodes))
    return episodes


def _validate(arrays: dict, meta: dict) -> None:
    if len(meta["demos"]) != len(arrays["n"]):
        raise ValueError("the meta and the arrays count different episodes")


def pack(demos: list[Demonstration]) -> tuple[dict[str, np.ndarray], dict]:
    """Arrays and meta of a list of demonstrations (references shared between them are stored once)."""
    refs: dict[int, int] = {}
    for d in demos:
        refs.setdefault(id(d.reference), len(refs))
    ref_list = list({id(d.reference): d.reference for d in demos}.values())
    inter = [d.interaction for d in demos if d.interaction is not None]
    ag = [d.agents for d in demos]
    cat = lambda parts, shape: np.concatenate([np.asarray(p).reshape(shape) for p in parts]) if parts \
        else np.zeros((0,) + shape[1:])   # noqa: E731
    arrays = {
        "n": np.array([d.n for d in demos], np.int64), "frames": cat([d.frames for d in demos], (-1,)),
        "xy": cat([d.xy for d in demos], (-1, 2)),
        "file_index": np.array([d.file_index for d in demos], np.int64),
        "track_id": np.array([d.track_id for d in demos], np.int64),
        "size": np.array([(d.length, d.width, d.v_des) for d in demos], float).reshape(-1, 3),
        "ref_index": np.array([refs[id(d.reference)] for d in demos], np.int64),
        "ref_n": np.array([len(r.xy) for r in ref_list], np.int64),
        "ref_xy": cat([r.xy for r in ref_list], (-1, 2)), "ref_left": cat([r.left_width for r in ref_list], (-1,)),
        "ref_right": cat([r.right_width for r in ref_list], (-1,)),
        "agent_count": np.array([len(a) for a in ag], np.int64),
        "agent_ids": cat([a.ids for a in ag], (-1,)).astype(np.int64),
        "agent_size": cat([np.c_[a.length, a.width] for a in ag], (-1, 2)),
        "agent_xy": cat([a.xy for a in ag], (-1, 2)), "agent_heading": cat([a.heading for a in ag], (-1,)),
        "agent_speed": cat([a.speed for a in ag], (-1,)), "agent_valid": cat([a.valid for a in ag], (-1,)).astype(bool),
        "other_scalars": np.array([(i.other_id, i.other_length, i.other_width, i.ego_s0, i.ego_first)
                                   for i in inter], float).reshape(-1, 5),
        "conflict_xy": np.array([i.conflict_xy for i in inter], float).reshape(-1, 2),
        "other_xy": cat([i.other_xy for i in inter], (-1, 2)), "other_s": cat([i.other_s for i in inter], (-1,)),
    }
    meta = {"demos": [{"key": d.key, "kind": d.kind, "scenario": d.scenario, "route": list(d.route),
                       "lanelets": list(d.lanelets), "split": d.split, "fold": d.fold, "meta": d.meta,
                       "interaction": d.interaction is not None} for d in demos],
            "ref_lanelets": [list(r.lanelet_ids) for r in ref_list]}
    return arrays, json.loads(json.dumps(meta, default=_plain))


def unpack(arrays: dict[str, np.ndarray], meta: dict) -> list[Demonstration]:
    """The demonstrations :func:`pack` stored, equal to the packed ones array for array."""
    a = arrays
    ref_at = np.r_[0, np.cumsum(a["ref_n"])]
    refs = [ReferencePath(a["ref_xy"][lo:hi], a["ref_left"][lo:hi], a["ref_right"][lo:hi], tuple(ids))
            for lo, hi, ids in zip(ref_at[:-1], ref_at[1:], meta["ref_lanelets"])]
    at = np.r_[0, np.cumsum(a["n"])]
    ag_at = np.r_[0, np.cumsum(a["agent_count"])]
    ag_frames = np.r_[0, np.cumsum(a["agent_count"] * a["n"])]
    out, k = [], 0
    inter_frames = 0
    for i, m in enumerate(meta["demos"]):
        n, fr = int(a["n"][i]), slice(at[i], at[i + 1])
        na, ags, agf = int(a["agent_count"][i]), slice(ag_at[i], ag_at[i + 1]), slice(ag_frames[i], ag_frames[i + 1])
        agents = Agents(a["agent_ids"][ags], a["agent_xy"][agf].reshape(na, n, 2),
                        a["agent_heading"][agf].reshape(na, n), a["agent_speed"][agf].reshape(na, n),
                        a["agent_size"][ags, 0], a["agent_size"][ags, 1], a["agent_valid"][agf].reshape(na, n))
        interaction = None
        if m["interaction"]:
            oid, oln, owd, s0, first = a["other_scalars"][k]
            of = slice(inter_frames, inter_frames + n)
            interaction = Interaction(int(oid), a["other_xy"][of], float(oln), float(owd), a["conflict_xy"][k],
                                      float(s0), a["other_s"][of], bool(first))
            k, inter_frames = k + 1, inter_frames + n
        length, width, v_des = (float(x) for x in a["size"][i])
        out.append(Demonstration(
            key=m["key"], kind=m["kind"], scenario=m["scenario"], file_index=int(a["file_index"][i]),
            track_id=int(a["track_id"][i]), frames=a["frames"][fr], xy=a["xy"][fr], length=length, width=width,
            route=tuple(m["route"]), lanelets=tuple(m["lanelets"]), reference=refs[int(a["ref_index"][i])],
            v_des=v_des, agents=agents, interaction=interaction, split=m["split"], fold=m["fold"], meta=m["meta"]))
    return out


def _plain(x):
    """numpy scalars in the meta as plain numbers."""
    return x.item() if isinstance(x, np.generic) else str(x)
