"""Typed configuration of SMIRLRoundabout-v0, merged recursively from plain dictionaries.

highway-env's ``configure()`` does a shallow ``dict.update``, so overriding one
key of a nested dict silently drops the nested defaults; here a nested dict
updates only the keys it names (:func:`roundabout_env.configs.merge_config`), and
an unknown key or a bad value raises a :class:`ConfigError` naming it.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Literal

from roundabout_env.configs import ConfigError, merge_config  # the project's one typed merge
from roundabout_env.features import ID_FEATURES, INTERACTION_FEATURES

__all__ = ["ConfigError", "merge_config", "EnvConfig", "AgentsConfig", "ObservationConfig", "ActionConfig",
           "RewardConfig", "RenderConfig"]


AGENT_MODES = ("log", "idm", "log_then_idm")
KINEMATIC_FEATURES = ("presence", "x", "y", "vx", "vy", "heading", "cos_h", "sin_h", "length", "width")
# observation types that pass Gymnasium's check_env here (tests/test_observation.py); the refused ones and why
OBSERVATION_TYPES = ("Kinematics", "OccupancyGrid", "LidarObservation")
REFUSED_OBSERVATION_TYPES = {
    "TimeToCollision": "highway-env's TimeToCollision grid is indexed by the lanes of a straight highway and "
                       "the ego's target speeds; on a roundabout use Kinematics (its route frame) and the "
                       "episode metric min_time_to_collision",
    "KinematicsGoal": "highway-env's KinematicsGoal is the parking env's goal pose; Kinematics with its route "
                      "frame carries the remaining distance to this env's goal along the route",
}
ROUTE_RANGE_KEYS = ("lateral_offset", "heading_error", "curvature", "speed_limit")


@dataclass(frozen=True)
class AgentsConfig:
    """How the recorded agents other than the ego move (per agent, in the spirit of Waymax's sim agents)."""

    mode: Literal["log", "idm", "log_then_idm"] = "log"
    # log_then_idm: replay until the ego comes this close [m], then IDM along the recorded route
    handover_distance: float = 15.0
    # per-track overrides {track_id: mode}, e.g. the interacting vehicle of an ID pair
    modes: dict = field(default_factory=dict)
    idm_time_headway: float = 1.5      # s
    idm_min_gap: float = 2.0           # m, bumper to bumper
    idm_comfort_acc: float = 1.5       # m/s^2
    idm_comfort_dec: float = 3.0       # m/s^2
    idm_delta: float = 4.0
    idm_look_ahead: float = 40.0       # m along the route within which leaders are searched
    idm_lateral_margin: float = 1.0    # m added to half widths when deciding a vehicle is on the route
    # IDM agents change to a lane beside theirs when highway-env's MOBIL says so (checked once a second),
    # over this many seconds of driving; only where the road network has lanes side by side
    idm_lane_change: bool = True
    idm_lane_change_time: float = 3.0  # s
    # each IDM agent's desired speed: this quantile of its own logged speed (not the map's limit); agents
    # never faster than idm_min_desired_speed in their log (waiting ones) take the episode's median
    idm_desired_speed_quantile: float = 0.9
    idm_min_desired_speed: float = 3.0  # m/s
    idm_prediction_horizon: float = 3.0  # s over which other vehicles are predicted onto an agent's path
    # reactive agents replay their own log (its station profile, on their own clock) while nobody around them
    # is off their log, react (IDM, gap acceptance) only to who is, and take their headway, minimum gap and
    # gaps at merges no larger than their log shows (docs/traffic.md); False: plain IDM from the logged entry
    idm_follow_log: bool = True
    # gap acceptance at the merges (docs/traffic.md): the recorded drivers' Troutbeck maximum-likelihood mean
    # critical gap and mean follow-up time, FT and SR pooled, without test data, measured by
    # `python benchmarks/bench_gap_acceptance.py --json-dir results` (results/gap_acceptance.json)
    critical_gap: float = 5.45         # s
    follow_up_time: float = 2.78       # s
    yield_line_offset: float = 3.5     # m from the ring lanes' centrelines to a yielding agent's front
    # a reactive agent appears only where it overlaps nobody (footprint grown by spawn_clearance) and nobody on
    # its path must brake harder than spawn_max_decel for it; until then it waits in a queue at its entry
    # (counted as queued), for spawn_patience seconds (None: as long as the episode lasts), then is dropped
    spawn_clearance: float = 0.5       # m
    spawn_max_decel: float = 4.0       # m/s^2
    spawn_patience: float | None = None  # s

    def __post_init__(self):
        _validate(self)


@dataclass(frozen=True)
class ObservationConfig:
    """``Kinematics`` is a vectorised version of highway-env's KinematicObservation; other highway-env
    observation types are built by its own factory with ``options``."""

    type: str = "Kinematics"
    vehicles_count: int = 8            # rows: the ego and its nearest agents
    features: tuple = ("presence", "x", "y", "vx", "vy", "cos_h", "sin_h")
    absolute: bool = False             # False: other agents' x, y, vx, vy relative to the ego
    normalize: bool = True
    clip: bool = True
    perception_distance: float = 50.0  # m
    see_behind: bool = True
    # [min, max] ranges mapped to [-1, 1] when normalising; the defaults fit a 50 m perception radius
    features_range: dict = field(default_factory=lambda: {
        "x": [-50.0, 50.0], "y": [-50.0, 50.0], "vx": [-20.0, 20.0], "vy": [-20.0, 20.0]})
    # the ego's route frame after the rows (the observation becomes one flat vector); None: on for Kinematics
    route: bool | None = None
    route_curvature_ahead: tuple = (5.0, 10.0, 20.0, 40.0)   # m beyond the ego where the curvature is read
    # [min, max] of the route frame's entries mapped to [-1, 1]; the remaining distance is normalised by the
    # map's longest route. Curvature 0.2 /m is a 5 m radius, tighter than any roundabout's ring or arm
    route_range: dict = field(default_factory=lambda: {
        "lateral_offset": [-5.0, 5.0], "heading_error": [-math.pi, math.pi], "curvature": [-0.2, 0.2],
        "speed_limit": [-20.0, 20.0]})
    # the ego row's x, y normalised by the map's extent (+ margin) instead of features_range: INTERACTION
    # maps reach 64 m (FT), 95 m (SR), 113 m (EP) from their centre (tests/test_observation.py)
    map_scaled_positions: bool = True
    map_margin: float = 10.0           # m beyond the outermost lanelet bound still inside [-1, 1]
    options: dict = field(default_factory=dict)  # extra arguments for other highway-env observation types

    def __post_init__(self):
        _validate(self)


@dataclass(frozen=True)
class ActionConfig:
    type: Literal["continuous", "proposal"] = "continuous"
    acceleration_range: tuple = (-5.0, 5.0)          # m/s^2, [-1, 1] maps onto it
    steering_range: tuple = (-math.pi / 4, math.pi / 4)  # rad
    n_proposals: int = 16              # K of the proposal action space
    decision_period: int = 10          # policy steps between two proposal decisions (1 s)
    proposal_horizon: int = 30         # steps of each proposal the ego tracks

    def __post_init__(self):
        _validate(self)


@dataclass(frozen=True)
class RewardConfig:
    """The default hand-written reward: sum of weight * term, terms reported in ``info["rewards"]``."""

    progress: float = 1.0     # per metre of the route, divided by the route length (1 for a whole route)
    collision: float = -1.0
    offroad: float = -1.0
    # feature names reported per step in info["features"] (roundabout_env.features); () to skip them
    features: tuple = ("v_des", "a_lon", "a_lat", "j_lon")

    def __post_init__(self):
        _validate(self)


@dataclass(frozen=True)
class RenderConfig:
    screen_width: int = 600
    screen_height: int = 600
    scaling: float = 4.0        # px / m
    centering_position: tuple = (0.5, 0.5)
    show_trajectories: bool = False

    def __post_init__(self):
        _validate(self)


@dataclass(frozen=True)
class EnvConfig:
    """SMIRLRoundabout-v0 configuration; the defaults run the embedded synthetic roundabout."""

    data_root: str | None = None              # an INTERACTION root; None: the synthetic roundabout
    # used with data_root: a scenario, a list of them, or "all" (every roundabout scenario of the root)
    scenario: str | tuple[str, ...] = "DR_USA_Roundabout_FT"
    # NID / ID: the demonstrations; drive: the whole recorded drives of the egos of the drive_of demonstrations
    episodes: Literal["NID", "ID", "drive"] = "NID"
    drive_of: Literal["NID", "ID"] = "ID"     # with episodes="drive": whose egos (an ID window is about 3 s)
    split: Literal["train", "test", "reserve", "all"] = "train"
    cache_episodes: bool = True               # read the episodes from the content-keyed cache (start-up <= 1 s)
    # sequential: every episode once per pass, in a permutation drawn from (reset seed, rank); random: draws
    order: Literal["sequential", "random"] = "sequential"
    rank: int = 0                             # a worker's rank: workers given one seed still play different orders
    horizon: int | None = None                # policy steps; None: the demonstration's length
    simulation_frequency: int = 10            # Hz; the log is replayed one frame per simulation step
    policy_frequency: int = 10                # Hz
    terminate_on_collision: bool = True
    terminate_on_offroad: bool = True
    # m the ego's centre may leave the drivable area before the episode ends off-road, and m a corner of its
    # footprint may leave it before the episode metric "offroad" counts it: the maps' lanelets are narrower
    # than the road where drivers cut exits, and the recorded drivers' whole drives reach almost 1 m (centre)
    # and 2 m (corner) outside FT's (training split; bench_driving_metrics, docs/observations-and-metrics.md)
    offroad_margin: float = 1.5
    offroad_corner_margin: float = 2.0
    # m short of the goal (the station where the human's drive ends, roundabout_env.episode.goal_station) that
    # counts as reaching it: covers the ego's tracking error when it replays the log (ADE < 0.1 m) with room
    goal_tolerance: float = 2.0
    agents: AgentsConfig = field(default_factory=AgentsConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    action: ActionConfig = field(default_factory=ActionConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    render: RenderConfig = field(default_factory=RenderConfig)

    def __post_init__(self):
        _validate(self)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _check(cond: bool, message: str) -> None:
    if not cond:
        raise ConfigError(message)


def _numbers(c: Any) -> None:
    """Every number of a config is a finite number (NaN and inf pass every comparison check silently)."""
    for f in dataclasses.fields(c):
        v = getattr(c, f.name)
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            _check(math.isfinite(v), f"{f.name} must be a finite number, got {v}")
        elif isinstance(v, tuple) and f.name.endswith("_range"):
            _check(len(v) == 2 and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                       and math.isfinite(x) for x in v),
                   f"{f.name} must be two finite numbers (min, max), got {list(v)}")


def _is_range(r) -> bool:
    return (isinstance(r, (list, tuple)) and len(r) == 2
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in r)
            and r[1] > r[0])


def _validate(c: Any) -> None:
    _numbers(c)
    if isinstance(c, EnvConfig):
        _check(c.simulation_frequency == 10, f"simulation_frequency must be 10 Hz (the recording rate), "
               f"got {c.simulation_frequency}")
        _check(c.policy_frequency in (1, 2, 5, 10),
               f"policy_frequency must divide the 10 Hz simulation (1, 2, 5 or 10), got {c.policy_frequency}")
        _check(c.rank >= 0, f"rank must be >= 0, got {c.rank}")
        _check(isinstance(c.scenario, str) or (len(c.scenario) > 0 and all(isinstance(s, str) for s in c.scenario)),
               f"scenario must be a scenario name, a non-empty list of them or 'all', got {c.scenario!r}")
        _check(c.horizon is None or c.horizon >= 1, f"horizon must be >= 1 step or None, got {c.horizon}")
        _check(c.offroad_margin >= 0, f"offroad_margin must be >= 0, got {c.offroad_margin}")
        _check(c.offroad_corner_margin >= 0, f"offroad_corner_margin must be >= 0, got {c.offroad_corner_margin}")
        _check(c.goal_tolerance >= 0, f"goal_tolerance must be >= 0, got {c.goal_tolerance}")
        needs_pair = [f for f in c.reward.features if f in INTERACTION_FEATURES]
        _check(c.episodes == "ID" or not needs_pair,
               f"reward.features {needs_pair} need the interacting vehicle of ID episodes (episodes is {c.episodes!r})")
    elif isinstance(c, AgentsConfig):
        _check(c.mode in AGENT_MODES, f"agents.mode {c.mode!r} is not one of {AGENT_MODES}")
        for k, m in c.modes.items():
            _check(m in AGENT_MODES, f"agents.modes[{k!r}] = {m!r} is not one of {AGENT_MODES}")
        _check(c.handover_distance >= 0, f"agents.handover_distance must be >= 0, got {c.handover_distance}")
        for name in ("idm_time_headway", "idm_comfort_acc", "idm_comfort_dec", "idm_delta", "idm_look_ahead",
                     "idm_lane_change_time"):
            _check(getattr(c, name) > 0, f"agents.{name} must be > 0, got {getattr(c, name)}")
        for name in ("idm_min_gap", "idm_lateral_margin", "idm_prediction_horizon", "critical_gap", "follow_up_time",
                     "yield_line_offset", "spawn_clearance"):
            _check(getattr(c, name) >= 0, f"agents.{name} must be >= 0, got {getattr(c, name)}")
        _check(c.spawn_patience is None or (isinstance(c.spawn_patience, (int, float))
                                            and not isinstance(c.spawn_patience, bool) and c.spawn_patience >= 0),
               f"agents.spawn_patience must be >= 0 s or null (the whole episode), got {c.spawn_patience!r}")
        for name in ("idm_min_desired_speed", "spawn_max_decel"):
            _check(getattr(c, name) > 0, f"agents.{name} must be > 0, got {getattr(c, name)}")
        _check(0 < c.idm_desired_speed_quantile <= 1,
               f"agents.idm_desired_speed_quantile must be in (0, 1], got {c.idm_desired_speed_quantile}")
    elif isinstance(c, ObservationConfig):
        _check(c.vehicles_count >= 1, f"observation.vehicles_count must be >= 1, got {c.vehicles_count}")
        _check(c.perception_distance > 0, "observation.perception_distance must be > 0")
        _check(c.type not in REFUSED_OBSERVATION_TYPES,
               f"observation.type {c.type!r} is not offered: {REFUSED_OBSERVATION_TYPES.get(c.type)}")
        _check(c.type in OBSERVATION_TYPES, f"observation.type {c.type!r} is not one of {OBSERVATION_TYPES}")
        _check(c.route in (None, True, False), f"observation.route must be true, false or null, got {c.route!r}")
        _check(not (c.route and c.type != "Kinematics"),
               f"observation.route is only available with type 'Kinematics', not {c.type!r}")
        _check(len(c.route_curvature_ahead) > 0 and all(
            isinstance(a, (int, float)) and not isinstance(a, bool) and math.isfinite(a) and a >= 0
            for a in c.route_curvature_ahead),
            f"observation.route_curvature_ahead must be distances >= 0 m, got {list(c.route_curvature_ahead)}")
        _check(set(c.route_range) == set(ROUTE_RANGE_KEYS),
               f"observation.route_range must have the keys {list(ROUTE_RANGE_KEYS)}, got {sorted(c.route_range)}")
        for k, r in c.route_range.items():
            _check(_is_range(r), f"observation.route_range[{k!r}] must be [min, max], got {r}")
        _check(c.map_margin >= 0, f"observation.map_margin must be >= 0 m, got {c.map_margin}")
        if c.type == "Kinematics":
            _check(len(c.features) > 0, f"observation.features is empty; choose from {', '.join(KINEMATIC_FEATURES)}")
            bad = [f for f in c.features if f not in KINEMATIC_FEATURES]
            _check(not bad, f"observation.features: unknown {bad}; available: {', '.join(KINEMATIC_FEATURES)}")
            bad = [k for k in c.features_range if k not in KINEMATIC_FEATURES]
            _check(not bad, f"observation.features_range: unknown keys {bad}; available: {', '.join(KINEMATIC_FEATURES)}")
            for k, r in c.features_range.items():
                _check(_is_range(r), f"observation.features_range[{k!r}] must be [min, max], got {r}")
    elif isinstance(c, ActionConfig):
        _check(c.type in ("continuous", "proposal"), f"action.type {c.type!r} is not 'continuous' or 'proposal'")
        for name in ("acceleration_range", "steering_range"):
            r = getattr(c, name)
            _check(len(r) == 2 and r[0] < r[1], f"action.{name} must be (min, max) with min < max, got {r}")
        _check(c.n_proposals >= 1, f"action.n_proposals must be >= 1, got {c.n_proposals}")
        _check(c.decision_period >= 1, f"action.decision_period must be >= 1, got {c.decision_period}")
        _check(c.proposal_horizon >= c.decision_period,
               f"action.proposal_horizon ({c.proposal_horizon}) must cover decision_period ({c.decision_period})")
    elif isinstance(c, RewardConfig):
        bad = [f for f in c.features if f not in ID_FEATURES]
        _check(not bad, f"reward.features: unknown {bad}; available: {', '.join(ID_FEATURES)}")
    elif isinstance(c, RenderConfig):
        _check(c.screen_width > 0 and c.screen_height > 0 and c.scaling > 0, "render sizes must be > 0")


