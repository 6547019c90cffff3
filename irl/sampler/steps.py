"""``sample(demo, config, rng)``: one demonstration's SampleSet, in the paper's three steps.

Paths by the discrete elastic band (:mod:`.paths`), pure-pursuit smoothing (:mod:`.smoothing`), suggested
and local speed profiles with yield/pass decisions (:mod:`.speed`); then every sample is checked against the
limits and, in space and time, against all recorded agents (:mod:`.collision`): what remains is feasible by
construction.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np

from roundabout_env.cache import reduced_precision
from roundabout_env.episode import Agents, final_station
from roundabout_env.kinematics import DT

from irl.sampler.collision import collides, disk_cover
from irl.sampler.config import SamplerConfig
from irl.sampler.filter_kernels import first_of_equal_rows
from irl.sampler.obstacles import leaders_ahead, near_agents, on_road, path_obstacles, touches_obstacles
from irl.sampler.paths import extend_reference, sample_paths
from irl.sampler.sampleset import SampleSet
from irl.sampler.smoothing import SmoothPaths, smooth_paths
from irl.sampler.speed import (Conflict, braking_envelope, conflict_window, decisions, local_samples,
                    smoothed_suggestions, suggested_profiles, within_limits)


def sample(demo, config: SamplerConfig | None = None, rng: np.random.Generator | int | None = 0) -> SampleSet:
    """Feasible trajectory samples for one demonstration (deterministic for a given seed / generator state).

    Under the goal-conditioned protocol a demonstration whose goal no feasible sample reaches (a few FT
    pairs) gets the free-end set instead, marked ``stats["goal"] = "free (goal unreachable)"``, so that
    every demonstration keeps a prediction."""
    return sample_protocols(demo, (config or SamplerConfig(),), rng)[0]


def sample_protocols(demo, configs, rng: np.random.Generator | int | None = 0) -> list[SampleSet]:
    """``[sample(demo, c, rng) for c in configs]`` with every config starting from the same generator state,
    as if sampled alone (each set is bit-identical to its own ``sample``), and what they share computed once.

    Configs that differ only in their goal fields (the protocols) share the paths, their smoothing and the
    suggested profiles, and the generator's state after them, unless the station goal extends the reach. A
    passed generator ends as ``sample`` with the last config leaves it."""
    seed = int(rng) if isinstance(rng, (int, np.integer)) else None
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    start = copy.deepcopy(rng.bit_generator.state)
    prefixes: dict = {}
    out = []
    for cfg in configs:
        rng.bit_generator.state = copy.deepcopy(start)
        ss = _sample(demo, cfg, rng, seed, prefixes)
        if len(ss) == 0 and cfg.goal == "station":   # continues this set's generator: never shared
            ss = _sample(demo, replace(cfg, goal="free"), rng, seed)
            ss = replace(ss, config_hash=cfg.hash, stats={**ss.stats, "goal": "free (goal unreachable)"})
        out.append(ss)
    return out


@dataclass(frozen=True, eq=False)
class _Prefix:
    """What a demonstration's sets share across protocols: paths, smoothing, suggested profiles."""

    obstacles: Agents
    smooth: SmoothPaths
    keep: np.ndarray
    conflict: Conflict | None
    s_conf: np.ndarray
    sug_s: np.ndarray
    sug_v: np.ndarray
    sug_path: np.ndarray
    sug_dec: np.ndarray
    sug_xy: np.ndarray
    rng_state: dict          # the generator's state after them


def _sample(demo, cfg: SamplerConfig, rng: np.random.Generator, seed: int | None, prefixes: dict | None = None
            ) -> SampleSet:
    """One set; ``prefixes``: the prefixes computed so far for this demonstration from the same generator state
    (filled in), keyed by what they depend on: the config but its goal fields, and the reach."""
    n = demo.n
    if n < 2:
        raise ValueError(f"demonstration {demo.key}: needs at least 2 frames, has {n}")
    init = demo.initial_state
    xy0, h0, v0, a0 = np.asarray(init["xy"], float), init["heading"], init["speed"], init["a_lon"]
    sc = cfg.speed
    v_hard = max(sc.speed_limit_factor * demo.v_des, v0 + sc.initial_speed_margin)
    horizon = (n - 1) * DT
    reach = min(v_hard * horizon, v0 * horizon + 0.5 * max(sc.a_acc_max, a0) * horizon ** 2) + 5.0
    s0, d0 = (float(x) for x in demo.reference.project(xy0))
    s_goal = None
    if cfg.goal == "station":   # the demonstration's final station along the route (see SamplerConfig)
        s_goal = goal_station(demo, s0)
        tolerance = cfg.goal_tolerance_of(demo.interaction is not None)
        reach = max(reach, s_goal - s0 + tolerance + 5.0)
    key = (_prefix_key(cfg), reach)
    pre = None if prefixes is None else prefixes.get(key)
    if pre is None:
        pre = _prefix(demo, cfg, rng, xy0, h0, v0, v_hard, s0, d0, reach)
        if prefixes is not None:
            prefixes[key] = pre
    else:
        rng.bit_generator.state = copy.deepcopy(pre.rng_state)
    smooth, keep, conflict, s_conf = pre.smooth, pre.keep, pre.conflict, pre.s_conf
    sug_s, sug_v, sug_path, sug_dec, sug_xy = pre.sug_s, pre.sug_v, pre.sug_path, pre.sug_dec, pre.sug_xy

    # --- local samples around each suggestion ---
    goal = None
    if s_goal is not None:   # each sample ends at its own draw from the goal band, on its own path
        goal = smooth.own_s(s_goal)[sug_path][:, None] + goal_offsets(rng, tolerance, cfg.goal_band,
                                                                      (len(sug_v), sc.n_local))
    goal_speed = None
    if s_goal is not None and cfg.goal_speed_tolerance is not None:   # ... and at the final speed's band
        goal_speed = np.maximum(float(demo.kin.speed[-1]) + goal_offsets(rng, cfg.goal_speed_tolerance, cfg.goal_band,
                                                                          (len(sug_v), sc.n_local)), 0.0)
    s, v, a, sidx = local_samples(sug_v, v0, a0, sc, rng, goal, goal_speed)
    p = sug_path[sidx]
    stats = {"paths": int(keep.sum()), "suggestions": int(len(sug_v)), "raw": int(len(s))}
    # one pass over the profiles decides the limits (positions and headings: below, of the samples kept)
    lim, dips = within_limits(s, v, a, s[:, -1] <= smooth.length, smooth.curvature, smooth.ds, p, v_hard,
                              sc.a_acc_max, sc.a_dec_max, sc.a_lat_max, sc.negative_speed_tol)
    stats["rejected_limits"] = int((~lim).sum())
    # the filters narrow one index into the raw samples; each (K, N) array is gathered once, at the end
    rows = np.nonzero(lim)[0]
    dec = decisions(s, s_conf[p[rows]], conflict, cfg.interaction, rows)
    good = dec != ""
    stats["rejected_decision"] = int((~good).sum())
    rows, dec = rows[good], dec[good]
    # duplicates (e.g. caps above the curve limit give equal suggestions) carry no information
    first = np.nonzero(_first_of_equal(p[rows], s, rows))[0]
    stats["duplicates"] = int(len(rows) - len(first))
    rows, dec = rows[first], dec[first]
    s, p = s[rows], p[rows]
    xy, hd = smooth.pose_at(p[:, None], s)
    hit = collides(xy, hd, demo.length, demo.width, pre.obstacles, cfg.collision.n_disks, cfg.collision.margin)
    stats["rejected_collision"] = int(hit.sum())
    free = ~hit if hit.any() else slice(None)   # (no copies when nothing collides)
    rows = rows[free]
    # tiny dips below zero clipped (bigger ones were rejected); speeds and accelerations enter no feature: kept
    # at the precision the cache stores
    v = np.where(dips[rows, None], v[rows], np.maximum(v[rows], 0.0))
    return SampleSet(demo.key, xy[free], reduced_precision(v), reduced_precision(a[rows]), hd[free],
                     dec[free], p[free], sidx[rows], reduced_precision(sug_v), sug_xy, sug_path, sug_dec,
                     smooth.xy, seed, cfg.hash, stats, s[free], sug_s, smooth.heading, smooth.ds)


@lru_cache(maxsize=64)
def _prefix_key(cfg: SamplerConfig) -> str:
    """What a prefix depends on in a config: all of it but the goal fields."""
    return replace(cfg, goal="free", goal_tolerance=1.0, interaction_goal_tolerance=None, goal_band="edges",
                   goal_speed_tolerance=None).hash


def _prefix(demo, cfg: SamplerConfig, rng: np.random.Generator, xy0: np.ndarray, h0: float, v0: float,
            v_hard: float, s0: float, d0: float, reach: float) -> _Prefix:
    """Paths (step I), their smoothing (II), and the suggested profiles with their decisions (III)."""
    n, sc = demo.n, cfg.speed
    look_max = cfg.smoothing.lookahead_min + cfg.smoothing.lookahead_gain * demo.v_des
    ref = extend_reference(demo.reference, s0 + reach + look_max + 2 * cfg.paths.knot_spacing + 5.0)
    e_off, e_r = disk_cover(demo.length, demo.width, cfg.collision.n_disks)

    obstacles, s_a, d_a = near_agents(demo, ref, s0, reach, cfg)
    path_xy, path_r = path_obstacles(obstacles, d_a, cfg)
    pset = sample_paths(ref, s0, d0, s0 + reach, demo.width, e_r, path_xy, path_r, cfg.paths, rng)
    smooth = smooth_paths(ref, pset, xy0, h0, demo.v_des, reach + 1.0, cfg.smoothing)
    touch = touches_obstacles(smooth, path_xy, path_r, e_off, e_r)
    if touch.any():   # the long look-ahead cuts corners: near static obstacles track more tightly
        sm = cfg.smoothing
        tight = replace(sm, lookahead_min=sm.tight_lookahead_min, lookahead_gain=sm.tight_lookahead_gain)
        redo = smooth_paths(ref, pset.subset(touch), xy0, h0, demo.v_des, reach + 1.0, tight)
        for a in ("xy", "heading", "curvature", "s_ref"):
            getattr(smooth, a)[touch] = getattr(redo, a)
    # paths that leave the road or still touch a static obstacle would only give rejected samples
    keep = on_road(smooth, ref, demo.width) & ~touches_obstacles(smooth, path_xy, path_r, e_off, e_r)
    keep = keep if keep.any() else np.ones_like(keep)
    pset, smooth = pset.subset(keep), smooth.subset(keep)
    keep = np.ones(len(pset.d), bool)
    P = smooth.xy.shape[0]

    # --- suggested profiles: one per (path, cap, lateral limit, acceleration [, stop deceleration]) ---
    caps = np.asarray(sc.cap_fractions) * demo.v_des
    if v0 > 0.5:   # caps around the initial speed (within the hard limit); v0 itself always (holding it)
        for off in sc.initial_speed_caps:
            c = min(v0 + off, v_hard)
            if c > 0.5 and (off == 0 or np.abs(caps - c).min() > 0.2):
                caps = np.r_[caps, c]
    lats = np.asarray(sc.a_lat_styles)
    pp, cc, ll = (x.ravel() for x in np.meshgrid(np.nonzero(keep)[0], caps, lats, indexing="ij"))
    env = braking_envelope(smooth.curvature[pp], smooth.ds, cc, ll, sc.a_brake)
    rows = np.arange(len(pp))
    stop_all = np.full(P, np.inf)
    if np.isfinite(pset.blocked_s):   # a static obstacle blocks the road: stop before it
        stop_all = smooth.own_s(pset.blocked_s - cfg.paths.knot_spacing) - demo.length / 2
    accs = np.asarray(sc.a_acc_styles)
    r_f, a_f = (x.ravel() for x in np.meshgrid(rows, accs, indexing="ij"))
    sugg = dict(row=r_f, acc=a_f, stop=stop_all[pp[r_f]], release=np.full(len(r_f), n), a_stop=np.full(len(r_f), sc.a_brake))

    conflict, s_conf = None, np.full(P, np.inf)
    inter = demo.interaction
    if inter is not None:
        conflict = conflict_window(inter.other_s, demo.length, inter.other_length, cfg.interaction)
        s_c_ref = float(demo.reference.project(np.asarray(inter.conflict_xy, float))[0])
        s_conf = smooth.own_s(s_c_ref)
        if conflict is not None:
            steps = int(np.ceil(cfg.interaction.yield_gap / DT - 1e-9))
            stops = np.asarray(cfg.interaction.stop_decels)
            r_y, a_y = (x.ravel() for x in np.meshgrid(rows, stops, indexing="ij"))
            line = np.minimum(s_conf[pp[r_y]] - conflict.r_ego - 0.05, stop_all[pp[r_y]])
            for k, vals in (("row", r_y), ("acc", np.full(len(r_y), accs.max())), ("stop", line),
                            ("release", np.full(len(r_y), conflict.t_out + steps + 1)), ("a_stop", a_y)):
                sugg[k] = np.r_[sugg[k], vals]
    leaders = leaders_ahead(obstacles, s_a, d_a, smooth, pset, ref, demo)
    sug_s, sug_v = suggested_profiles(env, smooth.ds, sugg["row"], pp[sugg["row"]], sugg["acc"], v0, n,
                                      sc.a_dec_max, sugg["stop"], sugg["release"], sugg["a_stop"],
                                      leaders, demo.length / 2, sc)
    sug_s, sug_v, orig = smoothed_suggestions(sug_s, sug_v, sc.suggestion_smoothing)
    sug_path = pp[sugg["row"]][orig]
    sug_dec = decisions(sug_s, s_conf[sug_path], conflict, cfg.interaction)
    if conflict is not None:   # suggestions realising no decision are dropped
        ok = sug_dec != ""
        sug_s, sug_v, sug_path, sug_dec = sug_s[ok], sug_v[ok], sug_path[ok], sug_dec[ok]
    sug_xy = smooth.pose_at(sug_path[:, None], sug_s)[0]
    return _Prefix(obstacles, smooth, keep, conflict, s_conf, sug_s, sug_v, sug_path, sug_dec, sug_xy,
                   copy.deepcopy(rng.bit_generator.state))


def _first_of_equal(p: np.ndarray, s: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """(len(rows),) the first of the samples ``s[rows]`` on the same path ``p`` with the same own arc lengths
    (every 5th frame, to 1 mm)."""
    marks = np.ascontiguousarray(np.round(s[rows, ::5], 3)) + 0.0   # + 0.0: -0.0 and 0.0 hash alike
    return first_of_equal_rows(np.ascontiguousarray(p, np.int64), marks, marks.view(np.uint64))


def goal_offsets(rng: np.random.Generator, tolerance: float, band: str, shape: tuple[int, int]) -> np.ndarray:
    """(S, n_local) offsets of the samples' goals from the demonstration's: uniform over +- ``tolerance``, or with
    ``band`` "edges" at +- ``tolerance`` (the largest spread within the band, see ``SamplerConfig.goal_band``);
    the first, unperturbed sample of each suggestion ends on the goal itself."""
    offsets = rng.uniform(-tolerance, tolerance, size=shape)
    if band == "edges":
        offsets = np.copysign(tolerance, offsets)
    offsets[:, 0] = 0.0
    return offsets


def goal_station(demo, s0: float) -> float:
    """The demonstration's final station from start station ``s0``, of its smoothed positions."""
    return final_station(demo.reference, demo.kin.xy, s0)