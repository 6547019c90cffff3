"""Parameters of the synthetic INTERACTION-format roundabout (geometry and traffic)."""
from __future__ import annotations

from dataclasses import dataclass

ARMS = ("E", "N", "W", "S")                 # arm order, anticlockwise from east
ARM_ANGLE = {"E": 0.0, "N": 90.0, "W": 180.0, "S": 270.0}   # degrees, direction from the ring centre


@dataclass(frozen=True)
class SyntheticConfig:
    """Geometry of the map and the driver population of the synthetic roundabout.

    Ranges ``(lo, hi)`` are sampled uniformly per driver.
    """

    # --- geometry (metres) ---
    centre: tuple[float, float] = (1000.0, 1000.0)   # local frame, like the real maps
    ring_radius: float = 18.0          # centreline radius of the single-lane ring
    lane_width: float = 4.0
    arm_offset: float = 3.0            # arm axis -> lane centreline (leaves a 2 m splitter island)
    entry_radius: float = 15.0         # fillet joining an arm lane tangentially to the ring
    arm_length: float = 55.0           # length of each entry / exit chain along its centreline
    yield_overlap: float = 0.0         # the yield line is where the entry lane overlaps the ring lane by this much
    point_spacing: float = 1.5         # boundary point spacing on curves
    # lanes side by side: the ring's lane 0 is the inner one (centreline radius ring_radius, the next ones
    # lane_width further out); an arm's lane 0 is its left one, and its lanes join the outermost ring lanes
    ring_lanes: int = 1
    arm_lanes: int = 1
    # --- traffic ---
    dt: float = 0.1
    arrival_rates: tuple[float, float, float, float] = (0.14, 0.1, 0.14, 0.1)  # veh/s at E, N, W, S
    # per arm (E, N, W, S): weights of the (first = right, straight, left) exits. W<->E is mostly straight
    # (the NID drives); N and S mostly turn right so that they rarely cut across the W<->E stream
    turn_shares: tuple[tuple[float, float, float], ...] = ((0.2, 0.7, 0.1), (0.55, 0.3, 0.15),
                                                           (0.2, 0.7, 0.1), (0.55, 0.3, 0.15))
    desired_speed: tuple[float, float] = (8.0, 11.0)
    max_accel: tuple[float, float] = (1.2, 2.0)
    comfort_decel: tuple[float, float] = (1.5, 2.5)
    max_decel: float = 6.0             # hard limit of any braking
    time_headway: tuple[float, float] = (0.5, 1.2)
    min_gap: tuple[float, float] = (1.0, 2.0)
    lateral_accel: tuple[float, float] = (2.0, 3.0)
    critical_gap: tuple[float, float] = (2.0, 4.0)   # seconds: ring vehicle's time to the merge point
    length: tuple[float, float] = (4.0, 5.0)
    width: tuple[float, float] = (1.7, 2.0)
    smoothing: float = 2.5             # metres: Gaussian smoothing of the route centreline (curvature continuity)
    anticipation: float = 1.0          # s: at a merge, followers count on the room a faster leader will leave
    yield_decel: float = 1.5           # a ring vehicle may have to brake this many comfortable decelerations
    merge_lookahead: float = 60.0      # metres before a merge point at which vehicles see each other
    # multi-lane only: the share of drivers who arrive in another lane than the one they enter the ring from
    # (and change lanes on the entry), and the share who change lanes on the exit arm
    lane_change_share: float = 0.3

    def __post_init__(self):
        checks = {
            "ring_radius": self.ring_radius > self.lane_width,
            "lane_width": self.lane_width > 0,
            "arm_offset": self.arm_offset >= self.lane_width / 2 - 1e-9,
            # the innermost fillet of a multi-lane arm is lane_width tighter per lane
            "entry_radius": self.entry_radius - (self.arm_lanes - 1) * self.lane_width > self.lane_width / 2,
            "arm_length": self.arm_length > 20.0,
            "point_spacing": self.point_spacing > 0,
            "dt": self.dt > 0,
            "yield_overlap": 0 <= self.yield_overlap < self.lane_width / 2,
            "yield_decel": self.yield_decel > 0,
            "anticipation": self.anticipation >= 0,
            "arrival_rates": len(self.arrival_rates) == 4 and min(self.arrival_rates) >= 0,
            "turn_shares": len(self.turn_shares) == 4 and all(len(w) == 3 and min(w) >= 0 and sum(w) > 0
                                                               for w in self.turn_shares),
            "smoothing": self.smoothing >= 0,
            # lane changes join neighbouring lanes only, and a ring lane change crosses one divider
            "ring_lanes": self.ring_lanes in (1, 2),
            "arm_lanes": 1 <= self.arm_lanes <= self.ring_lanes,
            "lane_change_share": 0 <= self.lane_change_share <= 1,
        }
        for name in ("desired_speed", "max_accel", "comfort_decel", "time_headway", "min_gap",
                     "lateral_accel", "critical_gap", "length", "width"):
            lo, hi = getattr(self, name)
            checks[name] = 0 < lo <= hi
        bad = [k for k, ok in checks.items() if not ok]
        if bad:
            raise ValueError("invalid SyntheticConfig value(s): "
                             + ", ".join(f"{k}={getattr(self, k)!r}" for k in bad))
