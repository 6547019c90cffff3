"""Synthetic roundabout traffic: Poisson arrivals, IDM car following on smoothed route centrelines,
curvature speed limits, and gap acceptance at the yield lines; written as an INTERACTION track CSV."""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from roundabout_env.synthetic.config import ARMS, SyntheticConfig
from roundabout_env.synthetic.geometry import LanePlan
from roundabout_env.synthetic.routes import DS, RouteSet

MOVING_SPEED = 0.1   # m/s: below it the heading is held (mm rounding makes it noise)
CSV_HEADER = "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width"


@dataclass(frozen=True, eq=False)
class Drivers:
    """Per-vehicle parameters, (V,) arrays in order of arrival time."""

    arrival: np.ndarray      # s
    route: np.ndarray        # route index
    v0: np.ndarray
    a: np.ndarray
    b: np.ndarray
    T: np.ndarray
    s0: np.ndarray
    a_lat: np.ndarray
    t_crit: np.ndarray
    length: np.ndarray
    width: np.ndarray


def sample_drivers(routes: RouteSet, config: SyntheticConfig, duration: float, rng: np.random.Generator) -> Drivers:
    """Poisson arrivals at every arm and each driver's exit and parameters."""
    arrival, route = [], []
    for k, (arm, rate) in enumerate(zip(ARMS, config.arrival_rates)):
        if rate <= 0:
            continue
        n = rng.poisson(rate * duration * 1.5) + 10         # enough gaps to cover the duration
        t = np.cumsum(rng.exponential(1.0 / rate, n))
        t = t[t < duration]
        exits = [ARMS[(k + d) % 4] for d in (1, 2, 3)]        # right, straight, left; never a U-turn
        p = np.asarray(config.turn_shares[k], float) / np.sum(config.turn_shares[k])
        choice = rng.choice(3, size=len(t), p=p)
        arrival.append(t)
        if config.arm_lanes == 1:
            route.append([routes.index(arm, exits[c]) for c in choice])
        else:
            route.append([routes.index(arm, exits[c], plan) for c, plan in zip(choice, _lane_plans(
                routes, config, arm, [exits[c] for c in choice], rng))])
    arrival = np.concatenate(arrival) if arrival else np.zeros(0)
    route = np.concatenate(route).astype(int) if route else np.zeros(0, int)
    order = np.argsort(arrival, kind="stable")
    V = len(order)
    u = lambda rng_range: rng.uniform(*rng_range, V)
    return Drivers(arrival[order], route[order], u(config.desired_speed), u(config.max_accel), u(config.comfort_decel),
                   u(config.time_headway), u(config.min_gap), u(config.lateral_accel), u(config.critical_gap),
                   u(config.length), u(config.width))


def _lane_plans(routes: RouteSet, config: SyntheticConfig, arm: str, exits: list[str],
                rng: np.random.Generator) -> list[LanePlan]:
    """Each driver's lanes on a multi-lane roundabout: an entry lane among those its turn may use
    (:meth:`RoundaboutGeometry.plans`), uniformly; ``lane_change_share`` of the drivers arrive in another
    lane (and change on the entry), as many leave the ring into one lane and change to another on the exit."""
    n = config.arm_lanes
    pick, other = rng.uniform(size=(len(exits), 3)), rng.integers(1, n, size=(len(exits), 2))
    out = []
    for (u_lane, u_arrive, u_leave), (o_arrive, o_leave), exit in zip(pick, other, exits):
        plans = routes.geometry.plans(arm, exit)
        enters = sorted({p.enter for p in plans})
        enter = enters[int(u_lane * len(enters))]
        ring_exit = next(p.ring_exit for p in plans if p.enter == enter)
        x = ring_exit - routes.geometry.ring_lane_of(0)
        arrive = (enter + o_arrive) % n if u_arrive < config.lane_change_share else enter
        leave = (x + o_leave) % n if u_leave < config.lane_change_share else x
        out.append(LanePlan(arrive, enter, ring_exit, leave))
    return out


@dataclass(frozen=True, eq=False)
class Simulation:
    """Result of :func:`simulate`: per vehicle, its first frame and arc lengths; drivers and routes."""

    drivers: Drivers
    routes: RouteSet
    first_frame: np.ndarray        # (V,) frame id of the first sample (-1: never entered)
    s: list[np.ndarray]            # per vehicle, arc length along its route per frame
    finished: np.ndarray           # (V,) left the map at its exit before the recording ended
    dt: float

    def positions(self, v: int) -> np.ndarray:
        return self.routes.routes[self.drivers.route[v]].position(self.s[v])

    def lane_changes(self, v: int) -> list[tuple[int, str, str]]:
        """(frame id, from lanelet, to lanelet) of vehicle ``v``'s lane changes on the map: the frame at which
        it crosses the divider (the middle of the change)."""
        out = []
        for s_cross, a, b in self.routes.routes[self.drivers.route[v]].lane_changes:
            k = np.flatnonzero(self.s[v] >= s_cross)
            if len(k) and k[0] > 0:
                out.append((int(self.first_frame[v] + k[0]), a, b))
        return out

    def track_ids(self) -> dict[int, int]:
        """The track id of every vehicle written to the track file (ids in order of appearance)."""
        order = np.argsort(np.where(self.first_frame > 0, self.first_frame, np.iinfo(int).max), kind="stable")
        kept = [int(v) for v in order if self.first_frame[v] >= 0 and len(self.s[v]) >= 2]
        return {v: k + 1 for k, v in enumerate(kept)}


def _speed_limits(routes: RouteSet, d: Drivers) -> np.ndarray:
    """(V, n) speed each driver may have at every grid point to brake comfortably for the curves ahead."""
    n = routes.n_grid
    g = np.arange(n) * DS
    curv = np.stack([np.pad(np.abs(r.curvature), (0, n - len(r.curvature)), mode="edge") for r in routes.routes])
    vc2 = np.minimum(d.a_lat[:, None] / np.maximum(curv[d.route], 1e-6), d.v0[:, None] ** 2)
    # v(s)^2 = min over s' >= s of vc(s')^2 + 2 b (s' - s): a reversed cumulative minimum
    w = vc2 + 2 * d.b[:, None] * g
    return np.sqrt(np.minimum.accumulate(w[:, ::-1], axis=1)[:, ::-1] - 2 * d.b[:, None] * g)


def _idm(v, v0, a, b, T, s0, gap, v_lead):
    s_star = s0 + np.maximum(v * T + v * (v - v_lead) / (2 * np.sqrt(a * b)), 0.0)
    return a * (1 - (v / np.maximum(v0, 0.1)) ** 4 - (s_star / np.maximum(gap, 0.05)) ** 2)


def simulate(routes: RouteSet, config: SyntheticConfig, duration: float, seed: int) -> Simulation:
    """Drive the traffic for ``duration`` seconds on the 0.1 s grid."""
    rng = np.random.default_rng(seed)
    d = sample_drivers(routes, config, duration, rng)
    dt, V = config.dt, len(d.arrival)
    off, is_merge, merge_other = routes.tables
    R = routes.routes
    length = np.array([r.length for r in R])[d.route]
    merge_s = np.array([r.merge_s for r in R])[d.route]
    yield_s = np.array([r.yield_s for r in R])[d.route]
    arm = np.array([ARMS.index(r.entry) for r in R])[d.route]
    arrive = np.array([r.plan.arrive for r in R])[d.route]     # the entry lane a vehicle appears in
    enter = np.array([r.plan.enter for r in R])[d.route]
    vlim = _speed_limits(routes, d)
    s_start, s_end = 0.5, length - 0.5        # appear and disappear just inside the outer lanelets
    s = np.zeros(V)
    v = np.zeros(V)
    state = np.zeros(V, int)                  # 0 waiting to enter the map, 1 driving, 2 gone
    committed = np.zeros(V, bool)             # past the point of no return at its own yield line
    first_frame = np.full(V, -1)
    # the queue of each arm's entry lane, in order of arrival (the drivers are sorted by it): vehicles enter
    # only at the head of their queue, so a pointer per queue replaces a scan of every vehicle each step
    lanes = [(k, lane) for k in range(4) for lane in range(config.arm_lanes)]
    queues = [np.flatnonzero((arm == k) & (arrive == lane)) for k, lane in lanes]
    heads = [0] * len(lanes)
    into_lane = [(arm == k) & ((arrive == lane) | (enter == lane)) for k, lane in lanes]
    kept_ids, kept_s = [], []         # per step, the vehicles sampled and their arc lengths
    n_steps = int(round(duration / dt))
    for step in range(n_steps):
        t = step * dt
        # --- arrivals: the first waiting vehicle of each arm enters when there is room ---
        for q, queue in enumerate(queues):
            if heads[q] == len(queue) or d.arrival[queue[heads[q]]] > t:
                continue
            i = queue[heads[q]]
            # the vehicles ahead in its lane, or changing into it
            ahead = np.flatnonzero((state == 1) & into_lane[q] & (s < yield_s))
            v_in = min(d.v0[i], vlim[i, 0])
            if len(ahead):
                j = ahead[np.argmin(s[ahead])]
                gap = s[j] - s_start - d.length[j] / 2 - d.length[i] / 2
                v_in = min(v_in, v[j] + 1.0)
                if gap < max(d.s0[i] + d.T[i] * v_in, 1.5 * v_in):
                    continue
            state[i], s[i], v[i], first_frame[i] = 1, s_start, v_in, step + 1   # sampled after this step, at t = (step + 1) dt
            heads[q] += 1
        act = np.flatnonzero(state == 1)
        if not len(act):
            continue
        sa, va, ra = s[act], v[act], d.route[act]
        La = d.length[act]
        idx = np.minimum((sa / DS).astype(int), routes.n_grid - 1)
        # --- leaders: other vehicles' positions along each vehicle's own route ---
        o = off[ra[:, None], ra[None, :], idx[None, :]]
        m = is_merge[ra[:, None], ra[None, :], idx[None, :]]
        proj = sa[None, :] + o
        com = committed[act]
        ok = ~np.isnan(o) & (proj > sa[:, None]) & ~np.eye(len(act), dtype=bool)
        ok &= ~m | (com[:, None] & com[None, :])     # uncommitted entrants are kept apart by their yield line
        gap = np.where(ok, proj - sa[:, None] - (La[:, None] + La[None, :]) / 2, np.inf)
        # at a merge, a driver behind a faster vehicle anticipates the room it is about to leave
        gap = gap + np.where(m, config.anticipation * np.maximum(va[None, :] - va[:, None], 0.0), 0.0)
        lead = np.argmin(gap, axis=1)
        g = gap[np.arange(len(act)), lead]
        vl = np.where(np.isfinite(g), va[lead], va)
        # --- gap acceptance of the entrants that have not committed yet ---
        ent = np.flatnonzero(~com)
        if len(ent):
            i = act[ent]
            mo = merge_other[ra[ent][:, None], ra[None, :]]           # (E, A)
            dk = mo - sa[None, :]                                      # ring vehicles' distance to the merge
            di = (merge_s[i] - sa[ent])[:, None]
            conf = ~np.isnan(mo) & com[None, :] & (dk > -La[None, :]) & (dk < config.merge_lookahead)
            Li, Lk = La[ent][:, None], La[None, :]
            vi, vk = va[ent][:, None], va[None, :]
            t_k = np.maximum(dk, 0) / np.maximum(vk, 0.5)
            # ring vehicle first: ahead in merge order (IDM then keeps the entrant behind it)
            ok_ahead = di - dk - (Li + Lk) / 2 + config.anticipation * np.maximum(vk - vi, 0) > 0
            # entrant first: the ring vehicle is more than the critical gap away and can let the entrant in
            # braking no harder than ``yield_decel`` times its comfortable deceleration
            gk = dk - di - (Li + Lk) / 2
            ak, bk = d.a[act][None, :], d.b[act][None, :]
            s_star = d.s0[act][None, :] + vk * d.T[act][None, :] + np.maximum(vk * (vk - vi), 0) / (2 * np.sqrt(ak * bk))
            ok_behind = (gk > 0) & (t_k >= d.t_crit[i][:, None]) \
                & (ak * (s_star / np.maximum(gk, 1e-3)) ** 2 <= config.yield_decel * bk)
            accept = np.all(~conf | ok_ahead | ok_behind, axis=1)
            front = sa[ent] + La[ent] / 2
            to_line = yield_s[i] - front
            stop = ~accept
            g_stop = np.where(stop, to_line, np.inf)
            closer = g_stop < g[ent]
            g[ent] = np.where(closer, g_stop, g[ent])
            vl[ent] = np.where(closer, 0.0, vl[ent])
            brake_dist = va[ent] ** 2 / (2 * d.b[i])
            committed[i[accept & (to_line <= brake_dist + 1.0)]] = True
        # --- IDM with the curvature speed limit just ahead as desired speed ---
        look = np.minimum(((sa + 0.3 * va) / DS).astype(int), routes.n_grid - 1)
        v0 = vlim[act, look]
        acc = _idm(va, v0, d.a[act], d.b[act], d.T[act], d.s0[act], g, vl)
        # the curve speed is a hard limit (IDM only tends to its desired speed): never exceed it next step
        nxt = np.minimum(((sa + va * dt) / DS).astype(int), routes.n_grid - 1)
        acc = np.minimum(acc, (vlim[act, nxt] - va) / dt)
        acc = np.clip(acc, -config.max_decel, d.a[act])
        v_new = np.maximum(va + acc * dt, 0.0)
        s[act] = sa + 0.5 * (va + v_new) * dt
        v[act] = v_new
        committed[act[s[act] + La / 2 >= yield_s[act]]] = True
        gone = s[act] > s_end[act]             # left the map during this step: no sample
        state[act[gone]] = 2
        kept_ids.append(act[~gone])
        kept_s.append(s[act[~gone]])
    # vehicles still on the map at the end keep their partial tracks
    ids = np.concatenate(kept_ids) if kept_ids else np.zeros(0, int)
    order = np.argsort(ids, kind="stable")    # by vehicle, each in step order
    kept = np.concatenate(kept_s)[order] if kept_s else np.zeros(0)
    per_vehicle = np.split(kept, np.cumsum(np.bincount(ids, minlength=V))[:-1])
    return Simulation(d, routes, first_frame, per_vehicle, state == 2, dt)


def track_table(sim: Simulation) -> np.ndarray:
    """Rows (track_id, frame_id, x, y, vx, vy, psi, length, width) of every vehicle that entered the map.

    Positions are rounded to the millimetre first; velocities are the forward difference of the
    rounded positions (the last frame repeats the one before) and the heading is held at standstill.
    """
    rows = []
    for vid, tid in sim.track_ids().items():
        xy = np.round(sim.positions(vid), 3)
        vel = np.diff(xy, axis=0) / sim.dt
        vel = np.round(np.vstack([vel, vel[-1:]]), 3) + 0.0     # + 0.0: no "-0.000" in the file
        speed = np.hypot(vel[:, 0], vel[:, 1])
        route = sim.routes.routes[sim.drivers.route[vid]]
        psi0 = np.interp(sim.s[vid][0], np.arange(len(route.heading)) * DS, np.unwrap(route.heading))
        psi = np.arctan2(vel[:, 1], vel[:, 0])
        moving = speed > MOVING_SPEED
        # hold the last moving heading (the path's heading before the first move)
        last = np.maximum.accumulate(np.where(moving, np.arange(len(psi)), -1))
        psi = np.where(last >= 0, psi[np.maximum(last, 0)], np.arctan2(np.sin(psi0), np.cos(psi0)))
        n = len(xy)
        frames = sim.first_frame[vid] + np.arange(n)
        rows.append(np.c_[np.full(n, tid), frames, xy, vel, psi,
                          np.full(n, sim.drivers.length[vid]), np.full(n, sim.drivers.width[vid])])
    return np.vstack(rows) if rows else np.zeros((0, 9))


def write_tracks_csv(path: str | os.PathLike, table: np.ndarray) -> None:
    """Write rows of :func:`track_table` in the INTERACTION vehicle_tracks format."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # one format of Python floats per row (tolist): formatting numpy scalars one field at a time took 0.25 s a file
    row = "%d,%d,%d,car,%.3f,%.3f,%.3f,%.3f,%.3f,%.2f,%.2f"
    lines = [CSV_HEADER] + [row % (tid, fid, int(fid) * 100, x, y, vx, vy, psi, length, width)
                            for tid, fid, x, y, vx, vy, psi, length, width in table.tolist()]
    path.write_text("\n".join(lines) + "\n")
