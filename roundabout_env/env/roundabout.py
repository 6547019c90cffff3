"""SMIRLRoundabout-v0: an ego vehicle among recorded roundabout traffic, on highway-env.

One episode per demonstration: the ego starts at the demonstration's initial
state, every other recorded agent is replayed from the log (or IDM-driven, per
agent), one log frame per 0.1 s simulation step. The template methods follow
highway-env (``_reset``, ``_reward``, ``_rewards``, ``_is_terminated``,
``_is_truncated``, ``_info``); the simulation loop is our own so that replayed
agents skip what they do not need (lane search, pairwise collision checks).

``roundabout_env`` does not import ``irl`` at module level: demonstrations
(real data), the synthetic roundabout's demonstrations, the features and the
sampler are imported inside the functions that need them, and episodes can be
injected instead (``demonstrations=``, ``road_map=``, ``proposer=``).
"""
from __future__ import annotations

import warnings
from typing import Callable, Sequence

import numpy as np
from highway_env.envs.common.abstract import AbstractEnv
from highway_env.road.road import Road

from ..kinematics import DT
from .actions import ProposalAction, ProposalRequest, make_action
from .config import ConfigError, EnvConfig, merge_config
from .observation import make_observation
from .road import MapRoadNetwork
from .vehicles import EgoVehicle, IDMParams, RecordedAgent, rectangles_overlap, route_path, tracking_action

FEATURE_WINDOW = 21   # frames of driven history the per-step feature terms are computed on (2 s)
_DATA_KEYS = ("data_root", "scenario", "episodes", "split")


class SMIRLRoundaboutEnv(AbstractEnv):
    """Gymnasium env ``SMIRLRoundabout-v0``; see :class:`~roundabout_env.env.config.EnvConfig` for options.

    ``demonstrations`` / ``road_map`` inject the episodes (any objects with the
    Demonstration / RoadMap attributes); ``proposer`` supplies the trajectories of
    ``action.type="proposal"`` (default: the SMIRL sampler).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(self, config: dict | None = None, render_mode: str | None = None, *,
                 demonstrations: Sequence | None = None, road_map=None,
                 proposer: Callable[[ProposalRequest], np.ndarray] | None = None):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(f"render_mode {render_mode!r} is not one of {self.metadata['render_modes']}")
        self.cfg = merge_config(EnvConfig(), config)
        self._injected = (demonstrations, road_map)
        self.proposer = proposer
        self.demonstration = None
        self.frame = 0
        self._episode_index = -1
        self._networks: dict[int, MapRoadNetwork] = {}
        self._load_episodes()
        self.proposal_rng = np.random.default_rng(0)
        super().__init__(config=None, render_mode=render_mode)

    # ------------------------------------------------------------------ configuration
    @classmethod
    def default_config(cls) -> dict:
        return cls._highway_config(EnvConfig())

    @staticmethod
    def _highway_config(c: EnvConfig) -> dict:
        """The plain dict highway-env's viewer and helpers read (``self.config``); ``self.cfg`` is the truth."""
        r = c.render
        return {
            "observation": {"type": c.observation.type}, "action": {"type": c.action.type},
            "simulation_frequency": c.simulation_frequency, "policy_frequency": c.policy_frequency,
            "screen_width": r.screen_width, "screen_height": r.screen_height,
            "centering_position": list(r.centering_position), "scaling": r.scaling,
            "show_trajectories": r.show_trajectories, "render_agent": True, "offscreen_rendering": None,
            "manual_control": False, "real_time_rendering": False, "neighbour_vehicles_connected_lanes": False,
        }

    def configure(self, config: dict | None) -> None:
        """Merge ``config`` recursively into the typed config (highway-env's configure is shallow)."""
        if config:
            old = self.cfg
            self.cfg = merge_config(self.cfg, config)
            if any(getattr(old, k) != getattr(self.cfg, k) for k in _DATA_KEYS):
                self._load_episodes()
        self.config = self._highway_config(self.cfg)
        self.config["offscreen_rendering"] = self.render_mode != "human"

    @property
    def frames_per_action(self) -> int:
        return self.cfg.simulation_frequency // self.cfg.policy_frequency

    def _load_episodes(self) -> None:
        demos, road_map = self._injected
        c = self.cfg
        if demos is not None:
            if road_map is None:
                raise ConfigError("demonstrations= given without road_map=")
            self.road_map, self.demonstrations = road_map, list(demos)
        else:
            from irl.demonstrations import load_demonstrations  # lazy: roundabout_env must not import irl
            from ..dataset import InteractionDataset
            if c.data_root is None:   # the embedded synthetic roundabout, generated and cached on demand
                from ..synthetic import SYNTHETIC_SCENARIO, default_root
                root, scenario = default_root(), SYNTHETIC_SCENARIO
            else:
                root, scenario = c.data_root, c.scenario
            ds = InteractionDataset(root)
            self.road_map = ds.load_map(scenario)
            dset = load_demonstrations(ds, scenario, kind=c.episodes, progress=False)
            self.demonstrations = dset.split(c.split)
        if not self.demonstrations:
            raise ConfigError(f"no {c.episodes} demonstrations in split {c.split!r}"
                              + (f" of {c.scenario} under {c.data_root}" if c.data_root else ""))
        self._episode_index = -1

    @property
    def network(self) -> MapRoadNetwork:
        key = id(self.road_map)
        if key not in self._networks:
            self._networks[key] = MapRoadNetwork(self.road_map)
            lo = np.min([np.min(l.centerline, 0) for l in self.road_map.lanelets.values()], 0)
            hi = np.max([np.max(l.centerline, 0) for l in self.road_map.lanelets.values()], 0)
            self._networks[key].centre = getattr(self.road_map, "center", (lo + hi) / 2)
        return self._networks[key]

    def define_spaces(self) -> None:
        self.observation_type = make_observation(self, self.cfg.observation)
        self.action_type = make_action(self, self.cfg.action, self.proposer)
        self.observation_space = self.observation_type.space()
        self.action_space = self.action_type.space()

    # ------------------------------------------------------------------ episodes
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._episode_index = -1   # a seeded reset restarts the episode sequence: same seed, same episodes
            self.proposal_rng = np.random.default_rng(seed)
        self._options = options or {}
        unknown = set(self._options) - {"config", "episode"}
        if unknown:
            raise ConfigError(f"reset options: unknown keys {sorted(unknown)} (known: config, episode)")
        return super().reset(seed=seed, options=options)

    def _next_episode(self) -> int:
        n = len(self.demonstrations)
        if "episode" in self._options:
            i = int(self._options["episode"])
            if not 0 <= i < n:
                raise ConfigError(f"reset option episode={i} outside 0..{n - 1}")
            return i
        if self.cfg.order == "random":
            return int(self.np_random.integers(n))
        self._episode_index = (self._episode_index + 1) % n
        return self._episode_index

    def _reset(self) -> None:
        self.episode = self._next_episode()
        demo = self.demonstration = self.demonstrations[self.episode]
        net = self.network
        self.road = Road(network=net, np_random=self.np_random, record_history=self.cfg.render.show_trajectories)
        self.road.frame = self.frame = 0
        st = demo.initial_state
        ego = EgoVehicle(self.road, st["xy"], st["heading"], st["speed"], demo.length, demo.width)
        ego.acceleration_range = tuple(self.cfg.action.acceleration_range)
        ego.steering_range = tuple(self.cfg.action.steering_range)
        self.controlled_vehicles = [ego]
        self.agents = self._make_agents(demo, net)
        self.road.vehicles = [ego] + [a for a in self.agents if a.present(0)]
        self._idm = [a for a in self.agents if a.mode != "log"]
        self.ego_xy = [ego.position.copy()]
        self.crashed = self.offroad = False
        self.s_start = self.s_prev = self.s_now = float(demo.reference.project(ego.position)[0])
        self._last_rewards = {"progress": 0.0, "collision": 0.0, "offroad": 0.0}
        self._feature_names = tuple(self.cfg.reward.features)
        if demo.interaction is None:
            self._feature_names = tuple(n for n in self._feature_names if n not in ("fut_dist", "fut_int_dist"))
        self._features_ok = True
        n_frames = demo.n - 1
        h = self.cfg.horizon if self.cfg.horizon is not None else n_frames // self.frames_per_action
        self.horizon = int(max(h, 1))
        if isinstance(self.action_type, ProposalAction):
            self.action_type.reset()

    def _make_agents(self, demo, net: MapRoadNetwork) -> list[RecordedAgent]:
        ag = demo.agents
        c = self.cfg.agents
        if len(ag) == 0:
            return []
        valid = np.asarray(ag.valid, bool)
        heading = np.nan_to_num(np.asarray(ag.heading, float))
        xy = np.asarray(ag.xy, float)
        # every agent's lane at every logged frame, in one vectorised lookup
        lanes = np.zeros(valid.shape, int)
        lanes[valid] = net.closest_lanes(xy[valid], heading[valid])
        params = IDMParams(c, demo.v_des)
        out = []
        for i, tid in enumerate(ag.ids):
            if not valid[i].any():
                continue
            mode = c.modes.get(int(tid), c.modes.get(str(int(tid)), c.mode))
            path = path_lanes = None
            if mode != "log":
                path, path_lanes = route_path(self.road_map, net, xy[i], valid[i])
            out.append(RecordedAgent(self.road, int(tid), xy[i], heading[i], np.nan_to_num(ag.speed[i]),
                                     valid[i], float(ag.length[i]), float(ag.width[i]), lanes[i], mode,
                                     c.handover_distance, params, path, path_lanes))
        return out

    # ------------------------------------------------------------------ simulation
    def _simulate(self, action=None) -> None:
        for k in range(self.frames_per_action):
            if k == 0 and action is not None:
                self.action_type.act(action)
            ego = self.vehicle
            for a in self._idm:
                a.hand_over(ego.position)
            ego.act()
            for a in self._idm:
                if a.present(self.frame):
                    a.act()
            self.frame += 1
            self.road.frame = self.frame
            dt = 1.0 / self.cfg.simulation_frequency
            ego.step(dt)
            for a in self.agents:
                if not a.finished:
                    a.step(dt)
            self.road.vehicles = [ego] + [a for a in self.agents if a.present(self.frame)]
            self._collisions()
            self.steps += 1
            self.ego_xy.append(ego.position.copy())
            if k < self.frames_per_action - 1:
                self._automatic_rendering()
        self.enable_auto_render = False

    def _collisions(self) -> None:
        """Ego against every present agent and IDM agents against the others, vectorised; replayed agents
        against each other are skipped (the log is what it is)."""
        vs = self.road.vehicles
        if len(vs) < 2:
            return
        pos = np.array([v.position for v in vs])
        hd = np.array([v.heading for v in vs])
        ln = np.array([v.LENGTH for v in vs])
        wd = np.array([v.WIDTH for v in vs])
        movers = [0] + [i for i, v in enumerate(vs) if i > 0 and v.driving]
        for i in movers:
            hit = rectangles_overlap(pos[i], hd[i], ln[i], wd[i], pos, hd, ln, wd)
            hit[i] = False
            if hit.any():
                vs[i].crashed = True
                for j in np.flatnonzero(hit):
                    vs[j].crashed = True

    # ------------------------------------------------------------------ reward, termination
    def _rewards(self, action) -> dict[str, float]:
        return dict(self._last_rewards)

    def _reward(self, action) -> float:
        ego = self.vehicle
        demo = self.demonstration
        self.s_prev, self.s_now = self.s_now, float(demo.reference.project(ego.position)[0])
        self.crashed = self.crashed or bool(ego.crashed)
        self.offroad = not bool(self.network.on_road(ego.position, self.cfg.offroad_margin))
        self._last_rewards = {"progress": (self.s_now - self.s_prev) / max(demo.reference.length, 1e-6),
                              "collision": float(ego.crashed), "offroad": float(self.offroad)}
        w = self.cfg.reward
        return float(w.progress * self._last_rewards["progress"] + w.collision * self._last_rewards["collision"]
                     + w.offroad * self._last_rewards["offroad"])

    @property
    def reached_goal(self) -> bool:
        return self.s_now >= self.demonstration.reference.length - self.cfg.goal_tolerance

    def _is_terminated(self) -> bool:
        return bool((self.cfg.terminate_on_collision and self.crashed)
                    or (self.cfg.terminate_on_offroad and self.offroad) or self.reached_goal)

    def _is_truncated(self) -> bool:
        return self.steps // self.frames_per_action >= self.horizon

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        if terminated or truncated:
            info["metrics"] = self.episode_metrics()
        return obs, reward, terminated, truncated, info

    def _info(self, obs, action=None) -> dict:
        info = {"speed": float(self.vehicle.speed), "crashed": bool(self.vehicle.crashed),
                "offroad": bool(self.offroad), "frame": self.frame, "episode_index": self.episode,
                "demonstration": self.demonstration.key, "rewards": dict(self._last_rewards)}
        feats = self.step_features()
        if feats is not None:
            info["features"] = feats
        return info

    # ------------------------------------------------------------------ features and metrics
    def _feature_context(self, lo: int, hi: int, xy: np.ndarray):
        from irl.features import FeatureContext  # lazy: roundabout_env must not import irl
        demo = self.demonstration
        inter = demo.interaction
        if inter is None or not any(n in ("fut_dist", "fut_int_dist") for n in self._feature_names):
            return FeatureContext(v_des=demo.v_des)
        other = np.asarray(inter.other_xy, float)[lo:hi]
        other_s = np.asarray(inter.other_s, float)[lo:hi]
        travelled = float(np.hypot(*np.diff(np.asarray(self.ego_xy[: lo + 1]), axis=0).T).sum()) if lo else 0.0
        return FeatureContext(v_des=demo.v_des, other_xy=other, other_s=other_s, ego_s0=inter.ego_s0 - travelled)

    def step_features(self) -> dict[str, float] | None:
        """Per-step feature terms (irl.features.per_step_terms) at the current frame, from the last
        ``FEATURE_WINDOW`` frames of the driven trajectory (causal: the end-of-window Savitzky-Golay fit)."""
        if not self._feature_names or not self._features_ok:
            return None
        hi = len(self.ego_xy)
        if hi < 2 or hi > self.demonstration.n and self.demonstration.interaction is not None:
            return None
        lo = max(0, hi - FEATURE_WINDOW)
        xy = np.asarray(self.ego_xy[lo:hi])
        try:
            from irl.features import per_step_terms
            terms = per_step_terms(xy, self._feature_context(lo, hi, xy), self._feature_names)
        except ImportError as e:
            warnings.warn(f"info['features'] disabled: irl.features is not available ({e})")
            self._features_ok = False
            return None
        row = terms.detach().numpy()[-1]
        return {n: float(v) for n, v in zip(self._feature_names, row)}

    def episode_metrics(self) -> dict:
        """Collision, off-road, progress, log divergence (ADE / FDE against the logged ego), driven features."""
        demo = self.demonstration
        xy = np.asarray(self.ego_xy)
        m = min(len(xy), demo.n)
        err = np.hypot(*(xy[:m] - demo.xy[:m]).T)
        out = {"collision": bool(self.crashed), "offroad": bool(self.offroad), "reached_goal": bool(self.reached_goal),
               "progress_m": self.s_now - self.s_start,
               "progress": (self.s_now - self.s_start) / max(demo.reference.length - self.s_start, 1e-6),
               "ade": float(err[1:].mean()) if m > 1 else 0.0, "fde": float(err[m - 1]),
               "steps": self.steps // self.frames_per_action, "frames": self.frame}
        if self._feature_names and self._features_ok and m >= 2:
            try:
                from irl.features import feature_array
                names = self._feature_names
                f = feature_array(xy[:m], self._feature_context(0, m, xy[:m]), names)
                out["features"] = {n: float(v) for n, v in zip(names, f)}
            except ImportError:
                pass
        return out

    # ------------------------------------------------------------------ helpers
    def log_action(self) -> np.ndarray:
        """The continuous action that makes the ego follow its own demonstration (one-step inverse model);
        for behaviour cloning, GCL warm starts and checking that replay reproduces the log."""
        demo, ego, f = self.demonstration, self.vehicle, self.frame
        n = demo.n
        nxt, after = demo.xy[min(f + 1, n - 1)], demo.xy[min(f + 2, n - 1)]
        phys = tracking_action(ego.position, ego.heading, ego.speed, ego.LENGTH, nxt, after,
                               self.cfg.action.acceleration_range, self.cfg.action.steering_range)
        return self.action_type.to_normalized(phys)
