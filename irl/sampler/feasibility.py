"""A feasibility check of sample sets that does not use the sampler's code (for ``smirl sample``, the
sampler benchmark and the tests): Savitzky-Golay kinematics of the positions against the hard limits,
shapely rectangles against every recorded agent and the ID's other vehicle."""
from __future__ import annotations

import numpy as np

from roundabout_env.episode import obstacles
from roundabout_env.kinematics import SPEED_FLOOR, along_across, smooth

TOL_SPEED, TOL_ACC = 0.1, 0.3   # m/s, m/s^2: the smoothing filter's error on exact profiles is below these


def _rectangles(xy, heading, length, width):
    import shapely
    c, s = np.cos(heading)[..., None], np.sin(heading)[..., None]
    corners = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]]) * [length / 2, width / 2]
    pts = xy[..., None, :] + np.stack([corners[:, 0] * c - corners[:, 1] * s, corners[:, 0] * s + corners[:, 1] * c], -1)
    return shapely.polygons(pts.reshape(-1, 4, 2))


def check_feasibility(demo, ss, config) -> dict:
    """Per-sample checks that do not use the sampler's code: (K,) bool arrays.

    start: the sample starts at the demonstration's smoothed initial position. limits: the
    Savitzky-Golay kinematics of the positions keep speed >= 0 and <= the hard limit, and the
    longitudinal and lateral accelerations within theirs (limits widened to the initial state, as
    the sampler does, plus the filter's tolerance). collision_free: shapely rectangles (from the
    positions' heading) never intersect a recorded agent's rectangle, nor the ID's other vehicle.
    """
    import shapely
    K, N = ss.xy.shape[:2]
    sc = config.speed
    init = demo.initial_state
    start = np.hypot(*(ss.xy[:, 0] - init["xy"]).T) < 1e-6
    _, vel, acc = smooth(ss.xy.transpose(1, 0, 2).reshape(N, 2 * K))  # the project's filter, batched as (N, 2K)
    vel, acc = (x.reshape(N, K, 2).transpose(1, 0, 2) for x in (vel, acc))
    speed = np.hypot(vel[..., 0], vel[..., 1])
    a_lon, a_lat = along_across(vel, acc, np.maximum(speed, SPEED_FLOOR))
    v_max = max(sc.speed_limit_factor * demo.v_des, init["speed"] + sc.initial_speed_margin)
    a_hi = max(sc.a_acc_max, init["a_lon"]) + TOL_ACC
    a_lo = -max(sc.a_dec_max, -init["a_lon"]) - TOL_ACC
    lat = max(sc.a_lat_max, abs(float(demo.kin.a_lat[0]))) + TOL_ACC
    limits = ((speed <= v_max + TOL_SPEED).all(1) & (a_lon <= a_hi).all(1) & (a_lon >= a_lo).all(1)
              & (np.abs(a_lat) <= lat).all(1))
    heading = np.arctan2(vel[..., 1], vel[..., 0])
    heading = np.where(speed > 0.2, heading, ss.heading)             # standing still: no direction in the positions
    # agents: recorded ones and the ID's other vehicle (it may not be among them)
    ob = obstacles(demo)
    a_xy, a_h, a_ok, a_len, a_wid = ob.xy, ob.heading, ob.valid.copy(), ob.length, ob.width
    # the sampler ignores agents the recorded ego already overlaps at frame 0 (recording noise): so does this
    ego0 = _rectangles(np.asarray(init["xy"])[None], np.array([init["heading"]]), demo.length, demo.width)[0]
    for a in range(len(a_xy)):
        if a_ok[a, 0] and shapely.intersects(ego0, _rectangles(a_xy[a, :1], a_h[a, :1], a_len[a], a_wid[a])[0]):
            a_ok[a] = False
    hit = np.zeros(K, bool)
    reach = np.hypot(demo.length, demo.width) / 2 + np.hypot(np.asarray(a_len), np.asarray(a_wid)) / 2   # (A,)
    for a, t in zip(*np.nonzero(a_ok)):
        near = np.nonzero(np.hypot(*(ss.xy[:, t] - a_xy[a, t]).T) < reach[a])[0]
        if len(near):
            ego = _rectangles(ss.xy[near, t], heading[near, t], demo.length, demo.width)
            other = _rectangles(a_xy[a, t][None], a_h[a, t][None], a_len[a], a_wid[a])[0]
            hit[near[shapely.intersects(ego, other)]] = True
    return {"start": start, "limits": limits, "collision_free": ~hit}


def feasibility_figures(demos, sets, config) -> dict:
    n = {"start": 0, "limits": 0, "collision_free": 0, "all": 0}
    total = 0
    for d in demos:
        c = check_feasibility(d, sets[d.key], config)
        for k, v in c.items():
            n[k] += int(v.sum())
        n["all"] += int((c["start"] & c["limits"] & c["collision_free"]).sum())
        total += len(sets[d.key])
    return {"samples": total, **{f"share_{k}": n[k] / total for k in n}}
