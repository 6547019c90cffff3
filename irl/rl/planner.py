"""Policies that drive SMIRLRoundabout-v0 in closed loop: the SMIRL planner, the IDM reference ego, log replay.

:class:`SMIRLPlanner` is a receding-horizon planner. Every decision (default 0.5 s) it predicts the other
vehicles from their present states (:func:`roundabout_env.env.prediction.predict_from_present`), samples
trajectories from the ego's live state with the SMIRL sampler along the ego's route, smoothed (:func:`smoothed`;
free end: it does not know where the human stopped), drops those its prediction says collide and those that
leave the road or the route's corridor (:func:`corridor_excess`), scores the rest with a learned
:class:`~irl.learning.trainer.Reward` through ``score`` plus the reward of the route left
(:meth:`SMIRLPlanner.cost_to_go`) and has the env track the best (the proposal action with one proposal). An ID
reward's interaction features are computed against the predicted vehicle crossing the ego's route ahead that
comes closest to it. ``privileged_future=True`` plans against the env's request instead, which carries the
logged future of replayed agents: a planner cannot know it; results using it are labelled so.

:class:`IDMEgo` drives the route with IDM and the reactive agents' own leader search and gap acceptance
(:class:`roundabout_env.env.traffic.Traffic`, called, not copied). :class:`LogReplay` follows the human.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from irl.data.demonstrations import Interaction
from irl.sampler import SamplerConfig, sample
from irl.sampler.collision import collides
from roundabout_env.env.actions import ProposalRequest
from roundabout_env.env.planning import PlanningProblem
from roundabout_env.env.metrics import footprint
from roundabout_env.env.prediction import Prediction, predict_from_present, stopped_behind
from roundabout_env.env.traffic import merge_plan
from roundabout_env.env.vehicles import IDMParams, idm_acceleration, tracking_action
from roundabout_env.episode import Agents
from roundabout_env.features import INTERACTION_FEATURES, FeatureContext
from roundabout_env.geometry import rectangles_overlap
from roundabout_env.reference import ReferencePath
from roundabout_env.kinematics import DT

PRIVILEGED_LABEL = "PRIVILEGED: plans against the logged future"
FAR = 1e3             # m: where an absent other vehicle is put (its interaction costs vanish)
RELEVANT = 15.0       # m: a predicted vehicle farther than this from the ego's route-following path is no "other"
LOOK_BACK = 10.0      # m of the route behind the ego's last station the planner projects onto
LOOK_AHEAD = 60.0     # m ahead of it (more than a decision can cover)
ON_ROUTE = 2.0        # m from the ego's route where a predicted vehicle's path meets it (the conflict point)


@dataclass(frozen=True)
class PlannerConfig:
    """The SMIRL planner's parameters. ``decision_period``: policy steps between decisions (0.1 s each);
    ``horizon``: frames planned (and tracked until the next decision); ``n_local``: the sampler's local
    samples per suggestion (a handful of candidates per decision, far fewer than a partition-function
    estimate); ``collision_margin``: metres added around the ego in the check against the prediction;
    ``lane_tolerance``: metres kept inside the env's off-road margins (``offroad_margin``, ``offroad_corner_margin``); ``max_offset``: metres from the route's centreline a candidate may stray (within the route's room);
    ``corridor_slope``: metres per metre by which that corridor narrows ahead of a narrower part of the route
    (an exit off a wide ring), so that the ego heads for it in time; ``reference_smoothing``: metres over which
    the route's centreline is smoothed before planning along it (0: as the map joins it); ``cost_to_go``: add
    the reward of the route left after a candidate (:meth:`SMIRLPlanner.cost_to_go`) to its score."""

    decision_period: int = 5
    horizon: int = 30
    n_local: int = 1
    collision_margin: float = 0.3
    lane_tolerance: float = 0.25
    max_offset: float = 1.0
    corridor_slope: float = 0.2
    reference_smoothing: float = 8.0
    cost_to_go: bool = True
    a_lat_styles: tuple[float, ...] = (1.8,)
    approach_length: float = 8.0
    privileged_future: bool = False

    def __post_init__(self) -> None:
        for name in ("decision_period", "horizon", "n_local"):
            if getattr(self, name) < 1:
                raise ValueError(f"PlannerConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.horizon < 5:
            raise ValueError(f"PlannerConfig.horizon must be >= 5 frames, got {self.horizon}")
        if not self.corridor_slope > 0:
            raise ValueError(f"PlannerConfig.corridor_slope must be > 0 m/m, got {self.corridor_slope}")
        for name in ("collision_margin", "lane_tolerance", "max_offset", "reference_smoothing"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"PlannerConfig.{name} must be >= 0 m, got {getattr(self, name)}")
        if not self.approach_length > 0:
            raise ValueError(f"PlannerConfig.approach_length must be > 0 m, got {self.approach_length}")
        if not self.a_lat_styles or not all(a > 0 for a in self.a_lat_styles):
            raise ValueError(f"PlannerConfig.a_lat_styles must be one or more lateral accelerations > 0 m/s^2, "
                             f"got {self.a_lat_styles}")

    @property
    def sampler(self) -> SamplerConfig:
        # one lateral style and no randomised paths: ~100 candidates per decision instead of ~1,500
        return SamplerConfig().replace(goal="free", speed={"n_local": self.n_local, "a_lat_styles": self.a_lat_styles},
                                       paths={"n_random_paths": 0, "approach_length": self.approach_length})

    def env_config(self) -> dict:
        """The env's action settings this planner drives through: one proposal, tracked for ``horizon``."""
        return {"action": {"type": "proposal", "n_proposals": 1, "decision_period": self.decision_period,
                           "proposal_horizon": self.horizon}}


@dataclass
class PlannerStats:
    decisions: int = 0
    fallbacks: int = 0          # decisions where no sample was free of the prediction (the env brakes)
    candidates: int = 0         # samples scored, summed over decisions


class SMIRLPlanner:
    """The proposer (``proposer=`` of the env) and the policy (``act(obs) -> 0``) of the SMIRL planner."""

    def __init__(self, reward, config: PlannerConfig = PlannerConfig()):
        self.reward, self.config = reward, config
        self.sampler_config = config.sampler
        # a network over trajectories (GCL) says so itself; a linear reward by its features
        self.interactive = bool(getattr(reward, "interactive", set(reward.names) & set(INTERACTION_FEATURES)))
        self.env = None
        self.stats = PlannerStats()
        self.last: dict = {}
        self._station: tuple[str, float] | None = None   # (episode key, the ego's station at the last decision)
        self._route_end_ahead = False                      # the local reference ends where the route does

    @property
    def privileged(self) -> bool:
        return self.config.privileged_future

    def attach(self, env) -> None:
        """The env whose map the prediction reads (its ``unwrapped`` road map and network)."""
        self.env = env.unwrapped

    def act(self, observation=None) -> int:
        return 0

    # ------------------------------------------------------------------ one decision
    def __call__(self, request: ProposalRequest) -> np.ndarray:
        if self.env is None:   # the env's own reset while it is built, before attach: the env's braking fallback
            return np.full((1, request.horizon, 2), np.nan)
        pred = self.predict(request)
        problem = self.problem(request, pred)
        other = self.other_vehicle(problem)
        ss = None
        if other is not None:   # the sampler offers yielding / passing profiles at its conflict
            ss = sample(replace(problem, interaction=other.interaction), self.sampler_config, request.rng)
        if ss is None or len(ss.xy) == 0:
            ss = sample(problem, self.sampler_config, request.rng)
        xy = ss.xy
        self.stats.decisions += 1
        out = np.full((1, request.horizon, 2), np.nan)
        if len(xy):
            free = ~collides(xy, ss.heading, problem.length, problem.width, problem.agents,
                             self.sampler_config.collision.n_disks, self.config.collision_margin)
            xy = xy[free & self.in_lanes(problem, xy)]
        self.last = {"prediction": pred, "candidates": xy, "best": None}
        if len(xy) == 0:
            self.stats.fallbacks += 1
            return out
        self.stats.candidates += len(xy)
        scores = np.asarray(self.reward.score(xy, self.context(problem, other, xy)), float)
        if self.config.cost_to_go:
            scores = scores + self.cost_to_go(problem, xy)
        best = int(np.argmax(np.where(np.isfinite(scores), scores, -np.inf)))
        self.last["best"] = xy[best]
        out[0] = xy[best, 1:]
        return out

    def predict(self, request: ProposalRequest) -> Prediction:
        """The other vehicles over the horizon: from their present states (default), or the request's rows
        (the logged future of replayed agents) with ``privileged_future``."""
        n = request.horizon + 1
        if self.privileged:
            valid = np.asarray(request.agents_valid, bool)
            keep = valid.any(1)
            return Prediction(np.flatnonzero(keep), np.nan_to_num(request.agents_xy[keep]),
                              np.nan_to_num(request.agents_heading[keep]), np.nan_to_num(request.agents_speed[keep]),
                              request.agents_length[keep], request.agents_width[keep], valid[keep])
        now = np.asarray(request.agents_valid, bool)[:, 0] if len(request.agents_valid) else np.zeros(0, bool)
        idx = np.flatnonzero(now)
        env = self.env
        pred = predict_from_present(env.road_map, env.network, request.agents_xy[idx, 0],
                                    request.agents_heading[idx, 0], request.agents_speed[idx, 0],
                                    request.agents_length[idx], request.agents_width[idx], n, DT)
        pred = replace(pred, agent=idx[pred.agent])
        return stopped_behind(pred, request.xy, request.heading, request.demonstration.length,
                              request.demonstration.width)

    def problem(self, request: ProposalRequest, pred: Prediction) -> PlanningProblem:
        """The planning problem of the request with the prediction as its obstacles (rows the ego cannot
        avoid left out, :meth:`unavoidable`)."""
        demo = request.demonstration
        state = {"xy": np.asarray(request.xy, float), "heading": float(request.heading),
                 "speed": max(float(request.speed), 0.0), "a_lon": float(request.a_lon)}
        ref = self.local_reference(demo, state["xy"], request.frame)
        keep = ~self.unavoidable(pred, demo, state, ref)
        ids = np.asarray(request.agents_ids)[pred.agent] if len(pred) else np.zeros(0, int)
        agents = Agents(ids[keep], pred.xy[keep], pred.heading[keep], pred.speed[keep], pred.length[keep],
                        pred.width[keep], pred.valid[keep])
        return PlanningProblem(key=f"{demo.key}@{request.frame}", reference=ref, v_des=float(demo.v_des),
                               length=float(demo.length), width=float(demo.width), agents=agents,
                               initial_state=state, n=request.horizon + 1)

    def in_lanes(self, problem: PlanningProblem, xy: np.ndarray) -> np.ndarray:
        """(M,) candidates that keep inside the env's off-road rules by ``lane_tolerance`` (the centre and the
        footprint's corners near enough the drivable area) and inside the route's corridor (:func:`corridor_excess`):
        replanning from wherever the ego is, a cost such as a_lat pulls it outwards on a ring decision after
        decision (a 3 s plan does not see the exit it is drifting past), and swerving round a vehicle in the way
        would stand for braking. An ego already outside the corridor keeps those that come back towards it.
        Without such candidates, those on the road that end nearest the corridor; without those, those most on
        the road."""
        c, net = self.config, self.env.network
        pts = xy[:, ::3]                                    # every 0.3 s
        step = np.diff(xy[:, ::3], axis=1)
        h = np.arctan2(step[..., 1], step[..., 0])
        h = np.concatenate([h, h[:, -1:]], 1)
        corners = footprint(pts, h, problem.length, problem.width)                    # (M, T', 4, 2)
        # the env's rules (the centre within offroad_margin, the corners within offroad_corner_margin), less
        # lane_tolerance for the tracking error
        cfg = self.env.cfg
        on = (net.on_road(corners, max(cfg.offroad_corner_margin - c.lane_tolerance, 0.0)).all(-1)
              & net.on_road(pts, max(cfg.offroad_margin - c.lane_tolerance, 0.0)))   # (M, T')
        ref, half = problem.reference, problem.width / 2
        s, d = ref.project(pts.reshape(-1, 2))
        s = s.reshape(len(xy), -1)
        beyond = max(cfg.offroad_margin - c.lane_tolerance, 0.0)
        out = corridor_excess(ref, s, d.reshape(s.shape), half, c.max_offset, c.corridor_slope, beyond)
        if self._route_end_ahead:   # the map ends with the route: the last car length of it is the goal, not a wall
            past = s >= ref.s[-1] - problem.length
            on, out = on | past, np.where(past, 0.0, out)
        road = on.all(1)
        s0, d0 = ref.project(problem.initial_state["xy"])
        out_now = float(corridor_excess(ref, s0, d0, half, c.max_offset, c.corridor_slope, beyond))
        # inside (or, having strayed, never farther out and back towards it by the end)
        steady = road & (out.max(1) <= out_now + 0.2) & (out[:, -1] <= max(out_now - 0.05, 0.0))
        if steady.any():
            return steady
        if road.any():   # those that end nearest the corridor
            final = np.where(road, out[:, -1], np.inf)
            return road & (final <= final.min() + 0.1)
        # an ego already off the road (a recording that starts beside the lanelets): those most on it; braking
        # where it stands would hold it there for good. An ego on the road brakes (the env's fallback).
        if len(xy) == 0 or net.on_road(xy[0, 0], cfg.offroad_margin - c.lane_tolerance):
            return road
        share = on.mean(1)
        return share >= share.max() - 0.05

    def local_reference(self, demo, xy: np.ndarray, frame: int) -> ReferencePath:
        """The route from a little behind the ego's station to its end, the station followed from decision to
        decision: a route through a roundabout passes near itself (entry and exit arms, a U-turn), and a
        projection onto the whole of it can jump ahead to a later part, and the ego would cut across."""
        ref = demo.reference
        if frame == 0 or self._station is None or self._station[0] != demo.key:
            s_prev = float(ref.project(np.asarray(demo.xy[0], float))[0])
        else:
            s_prev = self._station[1]
        lo = int(np.searchsorted(ref.s, s_prev - LOOK_BACK))
        hi = int(np.searchsorted(ref.s, s_prev + LOOK_AHEAD)) + 1
        lo = min(lo, max(len(ref.s) - 2, 0))
        sub = ReferencePath(ref.xy[lo:hi], ref.left_width[lo:hi], ref.right_width[lo:hi], ref.lanelet_ids)
        self._route_end_ahead = hi >= len(ref.s)
        s_now = float(sub.project(xy)[0]) + float(ref.s[lo])
        self._station = (demo.key, max(s_now, s_prev - 1.0))
        return smoothed(sub, self.config.reference_smoothing, demo.width / 2 + 0.3)

    @staticmethod
    def unavoidable(pred: Prediction, demo, state: dict, ref) -> np.ndarray:
        """(P,) rows the ego cannot plan around and need not: those overlapping it now, and followers (behind
        it on its route, driving its way), whose rear-ending it would be theirs to avoid."""
        if len(pred) == 0:
            return np.zeros(0, bool)
        xy0, h0 = pred.xy[:, 0], pred.heading[:, 0]
        over = rectangles_overlap(np.broadcast_to(state["xy"], xy0.shape), np.full(len(pred), state["heading"]),
                                  demo.length, demo.width, xy0, h0, pred.length, pred.width)
        s_e = float(ref.project(state["xy"])[0])
        s, d = ref.project(xy0)
        _, h_ref = ref.point(s)
        aligned = np.abs((h0 - h_ref + np.pi) % (2 * np.pi) - np.pi) < np.pi / 4
        behind = (s < s_e - demo.length / 2) & (np.abs(d) <= (demo.width + pred.width) / 2 + 0.5) & aligned
        return over | behind

    def other_vehicle(self, problem: PlanningProblem) -> "OtherVehicle | None":
        """The predicted row whose path comes onto the ego's route ahead of it (an entry or ring conflict) and
        comes closest to the ego driving on along its route at its speed (within :data:`RELEVANT`), with the
        point where its path meets the route as the conflict point. Only such rows: an ID demonstration's other
        vehicle is the one it shares a conflict point with, and a leader already on the route or a car passing
        beside it is left to the collision check (scored as a conflict, a leader slows the ego to a crawl)."""
        ag, ref = problem.agents, problem.reference
        if len(ag) == 0:
            return None
        st = problem.initial_state
        t = np.arange(problem.n) * DT
        s_ego = float(ref.project(st["xy"])[0])
        ego_xy, _ = ref.point(s_ego + st["speed"] * t)
        gap = np.where(ag.valid, np.hypot(*(ag.xy - ego_xy[None]).transpose(2, 0, 1)), np.inf)   # (P, T)
        s, d = (a.reshape(ag.xy.shape[:2]) for a in ref.project(ag.xy.reshape(-1, 2)))
        on = (np.abs(d) <= ON_ROUTE) & ag.valid
        first = np.argmax(on, 1)                                                         # (P,)
        rows = np.arange(len(ag))
        crossing = on.any(1) & (first > 0) & (s[rows, first] > s_ego)
        near = np.where(crossing, gap.min(1), np.inf)
        r = int(np.argmin(near))
        if not near[r] <= RELEVANT:
            return None
        xy, c = ag.xy[r], int(first[r])
        travelled = np.r_[0.0, np.cumsum(np.hypot(*np.diff(xy, axis=0).T))]
        inter = Interaction(other_id=int(ag.ids[r]), other_xy=xy, other_length=float(ag.length[r]),
                            other_width=float(ag.width[r]), conflict_xy=xy[c], ego_s0=float(s[r, c]) - s_ego,
                            other_s=travelled[c] - travelled, ego_first=False)
        return OtherVehicle(inter)

    def cost_to_go(self, problem: PlanningProblem, xy: np.ndarray) -> np.ndarray:
        """(M,) the reward of the route left after each candidate, up to a constant: the reward's best rate
        per metre times the station the candidate reaches. A learned reward scores a horizon by its mean
        features and has no term for getting anywhere, so a plan of a few seconds is best standing still or
        crawling round a bend (a_lat falls with the speed squared); yet every metre not driven now is driven
        later, at a cost. The rate is the best, over steady speeds along the route ahead (none faster than the
        sampler's limit), of the reward of driving the horizon at that speed divided by the metres it covers."""
        ref, st, n = problem.reference, problem.initial_state, problem.n
        s0 = float(ref.project(st["xy"])[0])
        v_max = self.sampler_config.speed.speed_limit_factor * problem.v_des
        v = np.linspace(1.0, max(v_max, 1.5), 12)
        steady, _ = ref.point(s0 + v[:, None] * (np.arange(n) * DT)[None])           # (V, N, 2)
        rate = np.asarray(self.reward.score(steady, self.context(problem, None, steady)), float) / (v * (n - 1) * DT)
        rate = rate[np.isfinite(rate)]
        if len(rate) == 0 or rate.max() >= 0:   # a reward that pays for time on the road: nothing to go
            return np.zeros(len(xy))
        return -float(rate.max()) * (ref.project(xy[:, -1])[0] - s0)

    def context(self, problem: PlanningProblem, other: "OtherVehicle | None", xy: np.ndarray) -> FeatureContext:
        """The features' context: the speed limit and, for an ID reward, the predicted other vehicle (none:
        one :data:`FAR` away, whose interaction costs are zero)."""
        if not self.interactive:
            return FeatureContext(v_des=problem.v_des)
        if other is None:
            return FeatureContext(v_des=problem.v_des, other_xy=xy[0] + FAR, other_s=np.full(problem.n, FAR),
                                  ego_s0=-FAR)
        inter = other.interaction
        return FeatureContext(v_des=problem.v_des, other_xy=inter.other_xy, other_s=inter.other_s,
                              ego_s0=inter.ego_s0)


def smoothed(ref: ReferencePath, sigma: float, keep: float = 0.0) -> ReferencePath:
    """``ref`` with its centreline smoothed over ``sigma`` metres (Gaussian; straight extensions keep its ends),
    kept at least ``keep`` metres inside its room, and its room measured from the new centreline. A route joined
    from lanelet centrelines can kink where they meet (a map's ring and arms drawn apart, curvature several
    times any driver's): planned along the kinks, the ego crawls round them, its station stalls and its
    Frenet offset swings across them."""
    xy = ref.xy
    if sigma <= 0 or len(xy) < 3:
        return ref
    step = max(float(ref.s[-1]) / (len(xy) - 1), 1e-6)
    pad = int(np.ceil(3 * sigma / step)) + 1
    t0, t1 = xy[1] - xy[0], xy[-1] - xy[-2]
    t0, t1 = t0 / max(np.hypot(*t0), 1e-9), t1 / max(np.hypot(*t1), 1e-9)
    k = step * np.arange(1, pad + 1)[:, None]
    from scipy.ndimage import gaussian_filter1d
    sm = gaussian_filter1d(np.vstack([xy[0] - t0 * k[::-1], xy, xy[-1] + t1 * k]), sigma / step, axis=0,
                           mode="nearest")[pad:-pad]
    # where smoothing cuts a bend beyond the room, back inside it (smoothed lightly again, and kept inside)
    for light in (True, False):
        s, d = ref.project(sm)
        left, right = ref.width_at(s)
        sm = ref.frenet_point(s, np.clip(d, -np.maximum(right - keep, 0.0), np.maximum(left - keep, 0.0)))
        if light:
            sm = gaussian_filter1d(sm, 1.0 / step, axis=0, mode="nearest")
    sm = sm[np.r_[True, np.hypot(*np.diff(sm, axis=0).T) > 1e-3]]
    s, d = ref.project(sm)
    left, right = ref.width_at(s)
    return ReferencePath(sm, np.maximum(left - d, 0.0), np.maximum(right + d, 0.0), ref.lanelet_ids)


def corridor_excess(ref: ReferencePath, s, d, half_width: float, max_offset: float, slope: float,
                    beyond: float = 0.0) -> np.ndarray:
    """Metres by which points at Frenet (``s``, ``d``) of ``ref`` lie outside the route's corridor (0 inside).

    The corridor is the route's room on each side less the ego's half width, plus ``beyond`` (what the road
    rules allow past the lanelets' bounds: drivers leave them on a map's narrow exits), at most ``max_offset``; it
    narrows ahead of every narrowing by ``slope`` metres per metre: where the route leaves a wide ring for a
    narrow exit, an ego far out on the ring must start back while it can still steer into the exit."""
    bound = np.minimum(np.c_[ref.left_width, ref.right_width] - half_width + beyond, max_offset)      # (R, 2)
    bound = np.maximum(bound, 0.0)
    # funnel(s_i) = min over j >= i of bound_j + slope (s_j - s_i): a reversed running minimum
    rev = np.minimum.accumulate((bound + slope * ref.s[:, None])[::-1], axis=0)[::-1]
    funnel = rev - slope * ref.s[:, None]
    s, d = np.asarray(s, float), np.asarray(d, float)
    left, right = np.interp(s, ref.s, funnel[:, 0]), np.interp(s, ref.s, funnel[:, 1])
    return np.maximum(np.maximum(d - left, -d - right), 0.0)


@dataclass(frozen=True)
class OtherVehicle:
    """The predicted vehicle an ID reward's interaction features are computed against: its path comes onto the
    ego's route ahead of the ego (an entry or ring conflict, not a leader already on it)."""

    interaction: Interaction


class LogReplay:
    """The human: the one-step inverse model onto the recorded drive (continuous actions)."""

    privileged = True   # it is the log

    def attach(self, env) -> None:
        self.env = env.unwrapped

    def act(self, observation=None) -> np.ndarray:
        return self.env.log_action()


@dataclass
class IDMEgo:
    """A rule-based ego: IDM along its route with the reactive agents' leader search and gap acceptance at
    the merges (:meth:`Traffic.leader`, :meth:`Traffic.yield_stop` on the ego itself, which they exclude
    from its own leaders and arrivals), tracked with the env's one-step inverse model (continuous actions).
    Its desired speed is the map's limit (``v_des``) times ``speed_factor``."""

    speed_factor: float = 0.8
    env: object = field(default=None, repr=False)
    privileged = False

    def attach(self, env) -> None:
        self.env = env.unwrapped
        self._episode = None

    def _start(self) -> None:
        u = self.env
        ego, ref = u.vehicle, u.demonstration.reference
        c = u.cfg.agents
        ego.params = IDMParams(c, self.speed_factor * u.demonstration.v_des)
        ego.path = ref
        lanes = u.network.closest_lanes(ref.xy, ref.heading)
        ego.path_lanes = lanes
        ego.merge_plan = merge_plan(u.traffic.lines, u.road_map, u.network, ref, lanes, ego.LENGTH,
                                    c.yield_line_offset, ego.params.s0)
        ego.committed, ego.reach_t = set(), {}
        ego.on_log = False   # the traffic rules read it; set per frame once the env observes the traffic
        self._episode = (id(u.demonstration), id(ego))

    def act(self, observation=None) -> np.ndarray:
        u = self.env
        ego = u.vehicle
        if self._episode != (id(u.demonstration), id(ego)):
            self._start()
        ref = ego.path
        s, d = (float(x) for x in ref.project(ego.position))
        ego.s = s
        u._observe_traffic()   # the frame's vehicles as the agents see them (ego first)
        p, v = ego.params, max(float(ego.speed), 0.0)
        leader = u.traffic.leader(ego)
        stop = u.traffic.yield_stop(ego)
        if stop is not None and (leader is None or stop - s < leader[0]):
            leader = (stop - s, 0.0)
        acc = idm_acceleration(p, v, leader)
        # the next two frames' targets along the route, the lateral offset fading out over a second
        v1 = max(v + acc * DT, 0.0)
        s1, s2 = s + v * DT, s + (v + v1) * DT
        pts = ref.frenet_point(np.array([s1, s2]), np.array([d * 0.9, d * 0.8]))
        a = u.cfg.action
        phys = tracking_action(ego.position, ego.heading, ego.speed, ego.LENGTH, pts[0], pts[1],
                               a.acceleration_range, a.steering_range)
        return u.action_type.to_normalized(phys)
