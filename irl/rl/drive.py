"""Closed-loop evaluation: policies driving SMIRLRoundabout-v0 on a scenario's test episodes, one metric set.

A policy is named as on ``smirl drive --policies``: ``log`` (the human's drive replayed), ``idm`` (the IDM
reference ego), ``planner:METHOD`` (the SMIRL planner with METHOD's learned reward), ``ppo:PATH`` (an SB3 PPO
zip, deterministic on the env's observation) or ``gcl-policy:PATH`` (GCL's policy zip on its own route
observation). Every (policy, episode) pair is one task of :func:`irl.executor.make_executor` (the local pool or
Ray, as the studies distribute demonstrations); each returns a row of the env's episode metrics (plus the
learned return and the driven positions), summarised as mean ± standard error over the episodes.
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Mapping, Protocol, runtime_checkable

import numpy as np

from irl.rl.planner import PRIVILEGED_LABEL, IDMEgo, LogReplay, PlannerConfig, SMIRLPlanner

POLICY_FORMS = ("log", "idm", "planner:METHOD", "ppo:PATH", "gcl-policy:PATH")
TTC_CAP = 3.0   # s: an episode with no vehicle on a collision course within the TTC look-ahead counts as 3 s
TERMINATIONS = ("goal", "horizon", "collision", "offroad")   # the env's termination reasons
STANDSTILL_SPEED = 0.3   # m/s: below it the ego stands (queueing, yielding, or stuck)
STUCK_S = 10.0           # s: a standstill this long is counted (the log row: how often the humans stood as long)

# (column, metric key, kind): kind "pct" is a mean of booleans in %, "num" a mean
COLUMNS = (("collision at fault %", "collision_at_fault", "pct"),
           ("collision not at fault %", "collision_not_at_fault", "pct"),
           ("off-road %", "offroad", "pct"), ("goal reached %", "reached_goal", "pct"),
           ("progress", "progress", "num"), ("ADE m", "ade", "num"), ("FDE m", "fde", "num"),
           ("min TTC s", "min_ttc", "num"), ("comfortable %", "ego_is_comfortable", "pct"),
           ("speed excess m/s", "max_speed_limit_excess", "num"), ("learned return", "learned_return", "num"))


@dataclass(frozen=True)
class PolicySpec:
    kind: str            # log, idm, planner, ppo, gcl-policy
    arg: str | None = None

    @property
    def name(self) -> str:
        return self.kind if self.arg is None else f"{self.kind}:{self.arg}"


def parse_policies(text: str, methods: tuple[str, ...]) -> list[PolicySpec]:
    """``--policies`` as specs; a bad entry is a ValueError naming it and the allowed forms."""
    allowed = f"allowed: {', '.join(POLICY_FORMS)} (METHOD one of {', '.join(methods)})"
    out = []
    entries = [e.strip() for e in str(text).split(",")]
    if not any(entries):
        raise ValueError(f"--policies {text!r}: no policy given; {allowed}")
    for e in entries:
        kind, sep, arg = e.partition(":")
        if e in ("log", "idm"):
            spec = PolicySpec(e)
        elif kind == "planner" and arg in methods:
            spec = PolicySpec("planner", arg)
        elif kind in ("ppo", "gcl-policy") and sep and arg:
            if not Path(arg).is_file():
                raise ValueError(f"--policies entry {e!r}: no file {arg}; {allowed}")
            spec = PolicySpec(kind, arg)
        else:
            raise ValueError(f"--policies entry {e!r} is not a policy; {allowed}")
        if spec in out:
            raise ValueError(f"--policies entry {e!r} is given twice")
        out.append(spec)
    return out


@dataclass(frozen=True)
class DriveConfig:
    """What is driven: ``episodes`` "drive" (the whole recorded drives of the ``kind`` test egos) or the
    demonstration windows ("NID" / "ID"); ``agents`` the other vehicles' mode; ``time_budget`` the episode's
    length as a multiple of the human's (a policy that yields longer still has time to reach the goal)."""

    data_root: str | None = None
    scenario: str = "DR_USA_Roundabout_FT"
    kind: str = "ID"
    episodes: str = "drive"
    split: str = "test"
    agents: str = "idm"
    seed: int = 0
    time_budget: float = 1.5
    planner: PlannerConfig = field(default_factory=PlannerConfig)

    def env_config(self) -> dict:
        cfg = {"episodes": self.episodes, "split": self.split, "agents": {"mode": self.agents},
               "order": "sequential"}
        if self.episodes == "drive":
            cfg["drive_of"] = self.kind
        if self.data_root is not None:
            cfg.update(data_root=str(self.data_root), scenario=self.scenario)
        return cfg


@dataclass(frozen=True)
class Task:
    config: DriveConfig
    policy: PolicySpec
    reward: str | None          # the planner's reward file
    scoring: str | None         # the reward file of the learned return (SMIRL's), or None
    episode: int
    gif: str | None = None      # write this episode's GIF here


# --------------------------------------------------------------------------- the environments of a process
_ENVS: dict = {}


def _env_for(task: Task, render: bool):
    """The (env, policy) of a task, built once per process and policy (start-up is paid once per worker)."""
    key = (task.config, task.policy, task.reward, render)
    if key not in _ENVS:
        _ENVS[key] = _build(task, render)
    return _ENVS[key]


def _build(task: Task, render: bool):
    import gymnasium
    from roundabout_env.registration import ENV_ID, register_envs
    register_envs()
    cfg = task.config.env_config()
    spec = task.policy
    kwargs = {"render_mode": "rgb_array"} if render else {}
    if spec.kind == "planner":
        from irl.model.reward import load_reward
        policy = SMIRLPlanner(load_reward(task.reward), task.config.planner)
        env = gymnasium.make(ENV_ID, config={**cfg, **task.config.planner.env_config()}, proposer=policy, **kwargs)
    elif spec.kind in ("ppo", "gcl-policy"):
        policy, env = _sb3_policy(spec, cfg, kwargs)
    else:
        policy = LogReplay() if spec.kind == "log" else IDMEgo()
        env = gymnasium.make(ENV_ID, config=cfg, **kwargs)
    policy.attach(env)
    return env, policy


class SB3Policy:
    """A stable-baselines3 PPO zip, deterministic on the (wrapped) env's observation."""

    privileged = False

    def __init__(self, path: str):
        from stable_baselines3 import PPO
        self.model = PPO.load(path, device="cpu")

    def attach(self, env) -> None:
        self.env = env

    def act(self, observation):
        return self.model.predict(observation, deterministic=True)[0]


@runtime_checkable
class DrivesOwnPolicy(Protocol):
    """A trainer's optional capability: ``policy_env(config, **make_kwargs) -> env``, the SMIRLRoundabout-v0
    set-up (observation, actions) in which the policy the method trains drives (GCL's PPO generator), so that a
    saved policy runs here without irl importing the method's module."""

    def policy_env(self, config: Mapping[str, Any], **make_kwargs: Any) -> Any: ...


def _sb3_policy(spec: PolicySpec, cfg: dict, kwargs: dict):
    """PPO zips take the env's default observation and the action type of their action space (``PATH.env.json``
    beside the zip, when present, holds the env config overrides it was trained with); GCL's policy takes its own config and
    route observation (the method's ``policy_env``)."""
    import json

    import gymnasium
    from roundabout_env.registration import ENV_ID
    policy = SB3Policy(spec.arg)
    if spec.kind == "gcl-policy":   # through the method seam: irl never imports a baseline's module
        from irl.learning.trainer import make_trainer
        trainer = make_trainer("GCL")
        if not isinstance(trainer, DrivesOwnPolicy):
            raise ValueError("gcl-policy: the registered GCL method offers no policy_env (DrivesOwnPolicy)")
        return policy, trainer.policy_env(cfg, **kwargs)
    side = Path(spec.arg).with_suffix(".env.json")
    over = json.loads(side.read_text()) if side.is_file() else {}
    # the action type from the model itself: Discrete(K) is K proposals (the env's SMIRL sampler proposes)
    space = policy.model.action_space
    action = ({"type": "proposal", "n_proposals": int(space.n)} if isinstance(space, gymnasium.spaces.Discrete)
              else {"type": "continuous"})
    return policy, gymnasium.make(ENV_ID, config={**over, **cfg, "action": {**action, **over.get("action", {})}},
                                  **kwargs)


# --------------------------------------------------------------------------- one episode
def run_task(task: Task) -> dict:
    """Drive one episode; the row of its metrics (and the driven and the human's positions)."""
    env, policy = _env_for(task, render=task.gif is not None)
    u = env.unwrapped
    obs, _ = env.reset(seed=task.config.seed, options={"episode": task.episode})
    u.horizon = max(1, int(math.ceil(u.horizon * task.config.time_budget)))
    frames = [env.render()] if task.gif else []
    decisions0 = getattr(getattr(policy, "stats", None), "decisions", 0)
    t0 = time.perf_counter()
    while True:
        obs, _, terminated, truncated, info = env.step(policy.act(obs))
        if task.gif:
            frames.append(env.render())
        if terminated or truncated:
            break
    seconds = time.perf_counter() - t0
    m = info["metrics"]
    demo = u.demonstration
    driven = np.asarray(u.ego_xy, float)
    row = {"policy": task.policy.name, "episode": demo.key, "index": task.episode,
           "termination": m["termination"], "frames": int(m["frames"]), "seconds": seconds,
           **{key: _value(m, key) for _, key, _ in COLUMNS if key not in ("learned_return", "min_ttc")},
           "min_ttc": min(float(m["min_time_to_collision_s"]), TTC_CAP),
           "ego_contacts": m["ego_contacts"], "privileged": bool(getattr(policy, "privileged", False)),
           "longest_standstill_s": longest_standstill(driven),
           "learned_return": learned_return(task.scoring, driven, demo.v_des)}
    if task.policy.kind == "planner":
        row["decisions"] = policy.stats.decisions - decisions0
    row["xy"], row["human_xy"] = driven, np.asarray(demo.xy, float)
    if task.gif:
        _write_gif(frames, task.gif)
    return row


def longest_standstill(xy: np.ndarray, dt: float = 0.1) -> float:
    """Seconds of the longest stretch the ego stood (below :data:`STANDSTILL_SPEED`) in a driven trajectory."""
    if len(xy) < 2:
        return 0.0
    still = np.r_[False, np.hypot(*np.diff(xy, axis=0).T) / dt < STANDSTILL_SPEED, False]
    edges = np.flatnonzero(np.diff(still.astype(int)))   # starts and ends of the standing stretches
    return float((edges[1::2] - edges[::2]).max(initial=0) * dt)


def _value(m: dict, key: str):
    v = m[key]
    return bool(v) if isinstance(v, (bool, np.bool_)) else float(v)


_SCORERS: dict = {}


def learned_return(path: str | None, xy: np.ndarray, v_des: float) -> float:
    """The learned reward of the driven trajectory (its features over the whole drive; an ID reward's
    interaction features are 0: a drive has no one other vehicle), NaN without a reward file."""
    if path is None or len(xy) < 3:
        return float("nan")
    from irl.model.reward import load_reward
    from roundabout_env.features import INTERACTION_FEATURES, FeatureContext
    if path not in _SCORERS:
        _SCORERS[path] = load_reward(path)
    r = _SCORERS[path]
    if getattr(r, "interactive", set(r.names) & set(INTERACTION_FEATURES)):
        from irl.rl.planner import FAR
        ctx = FeatureContext(v_des=v_des, other_xy=xy + FAR, other_s=np.full(len(xy), FAR), ego_s0=-FAR)
    else:
        ctx = FeatureContext(v_des=v_des)
    return float(r.score(xy[None], ctx)[0])


def _write_gif(frames: list, path: str) -> None:
    from PIL import Image
    imgs = [Image.fromarray(np.asarray(f, np.uint8)) for f in frames[::2] if f is not None]
    if imgs:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        imgs[0].save(path, save_all=True, append_images=imgs[1:], duration=200, loop=0)


# --------------------------------------------------------------------------- many episodes
def episode_count(config: DriveConfig) -> int:
    env, _ = _env_for(Task(config, PolicySpec("log"), None, None, 0), render=False)
    return len(env.unwrapped.demonstrations)


def drive(config: DriveConfig, policies: list[PolicySpec], rewards: dict[str, str], episodes: list[int],
          executor=None, progress: bool = True, gifs: dict | None = None, scoring: str | None = None) -> list[dict]:
    """Rows of every (policy, episode), in policy then episode order. ``rewards``: method -> reward file for
    the planners; ``gifs``: (policy name, episode index) -> GIF path; ``executor``: irl.executor's."""
    from tqdm.auto import tqdm

    from irl.executor import Failure, make_executor
    tasks = [Task(config, p, rewards.get(p.arg) if p.kind == "planner" else None, scoring, e,
                  (gifs or {}).get((p.name, e))) for p in policies for e in episodes]
    ex = executor or make_executor()
    rows: list = [None] * len(tasks)
    failures = {}
    with tqdm(total=len(tasks), desc="drive", unit="episode", disable=not progress) as bar:
        for i, res in ex.map_batched(run_task, tasks):
            if isinstance(res, Failure):
                failures[f"{tasks[i].policy.name} episode {tasks[i].episode}"] = res
            rows[i] = res
            bar.update()
    if failures:
        from irl.executor import raise_failures
        raise_failures("smirl drive", failures)
    return rows


def summary(rows: list[dict]) -> dict:
    """Per policy: every column's mean and standard error over its episodes (booleans in %), counts."""
    out = {}
    for name in dict.fromkeys(r["policy"] for r in rows):
        rs = [r for r in rows if r["policy"] == name]
        s = {"episodes": len(rs), "privileged": any(r["privileged"] for r in rs),
             "at_fault_collisions": int(sum(r["collision_at_fault"] for r in rs))}
        for col, key, kind in COLUMNS:
            v = np.array([float(r[key]) for r in rs], float)
            v = v[np.isfinite(v)] * (100.0 if kind == "pct" else 1.0)
            s[key] = {"mean": float(v.mean()) if len(v) else float("nan"),
                      "se": float(v.std(ddof=1) / np.sqrt(len(v))) if len(v) > 1 else float("nan")}
        dec = [r["decisions"] for r in rs if "decisions" in r]
        if dec:
            s["decisions_per_s"] = float(sum(dec) / max(sum(r["seconds"] for r in rs), 1e-9))
        out[name] = s
    return out


def table(summ: dict) -> dict:
    """The result table (irl.results) of a summary: one row per policy, "mean ± se" cells."""
    rows = []
    for name, s in summ.items():
        cells = [name + (f" ({PRIVILEGED_LABEL})" if s["privileged"] and name != "log" else ""), str(s["episodes"]),
                 str(s["at_fault_collisions"])]
        for _, key, kind in COLUMNS:
            m, se = s[key]["mean"], s[key]["se"]
            digits = 1 if kind == "pct" else 2
            cells.append("-" if not np.isfinite(m) else f"{m:.{digits}f} ± {se:.{digits}f}" if np.isfinite(se)
                         else f"{m:.{digits}f}")
        rows.append(cells)
    return {"columns": ["policy", "episodes", "at-fault collisions", *(c for c, _, _ in COLUMNS)], "rows": rows,
            "note": "mean ± standard error over the episodes; min TTC capped at 3 s (none on a collision course "
                    "within nuPlan's 3 s look-ahead); learned return: the SMIRL reward of the whole driven "
                    "trajectory (higher is more human-like by it)"}


def terminations_table(rows: list[dict]) -> dict:
    """Why each policy's episodes ended (% of its episodes), and how many stood still for :data:`STUCK_S` or
    longer at a stretch: where the goal column falls short, whether time ran out on a slow drive or a stuck
    one, or whether a contact or the road ended it."""
    out = []
    for name in dict.fromkeys(r["policy"] for r in rows):
        rs = [r for r in rows if r["policy"] == name]
        share = [100.0 * sum(r["termination"] == t for r in rs) / len(rs) for t in TERMINATIONS]
        stuck = [r.get("longest_standstill_s", 0.0) >= STUCK_S for r in rs]
        timed_out_stuck = sum(s and r["termination"] == "horizon" for s, r in zip(stuck, rs))
        out.append([name, str(len(rs)), *(f"{x:.1f}" for x in share), str(sum(stuck)), str(timed_out_stuck)])
    return {"columns": ["policy", "episodes", "goal %", "time budget %", "collision %", "off-road %",
                        f"stood ≥ {STUCK_S:.0f} s", f"time budget, stood ≥ {STUCK_S:.0f} s"],
            "rows": out, "note": f"how the episodes ended (the env's termination); stood: the ego below "
                                 f"{STANDSTILL_SPEED} m/s for {STUCK_S:.0f} s or more at a stretch (queued, yielding "
                                 "or stuck); the last column: of the episodes that ran out of time, those"}


def paired(rows: list[dict], a: str, b: str, keys=("ade", "ego_is_comfortable", "learned_return")) -> dict | None:
    """Policy ``a`` minus ``b`` on the episodes both drove: mean difference, 95 % bootstrap interval, Wilcoxon p."""
    from irl.evaluation.significance import bootstrap_interval, wilcoxon_p
    ra = {r["index"]: r for r in rows if r["policy"] == a}
    rb = {r["index"]: r for r in rows if r["policy"] == b}
    common = sorted(set(ra) & set(rb))
    if len(common) < 2:
        return None
    out = {"a": a, "b": b, "episodes": len(common), "rows": []}
    for key in keys:
        d = np.array([float(ra[i][key]) - float(rb[i][key]) for i in common])
        d = d[np.isfinite(d)]
        if len(d) < 2:
            continue
        lo, hi = bootstrap_interval(d)
        out["rows"].append([key, f"{d.mean():.3g}", f"[{lo:.3g}, {hi:.3g}]", f"{wilcoxon_p(d):.3g}", str(len(d))])
    return out


def paired_table(p: dict) -> dict:
    return {"columns": ["figure", f"mean {p['a']} − {p['b']}", "95 % bootstrap interval", "Wilcoxon p", "episodes"],
            "rows": p["rows"], "note": f"paired over the episodes both policies drove ({p['episodes']}); "
                                       "ego_is_comfortable as 0/1 (a positive difference: more comfortable)"}


def markdown(tab: dict, title: str) -> str:
    head = "| " + " | ".join(tab["columns"]) + " |"
    sep = "|" + "|".join("---" for _ in tab["columns"]) + "|"
    body = "\n".join("| " + " | ".join(r) + " |" for r in tab["rows"])
    return f"**{title}**\n\n{head}\n{sep}\n{body}\n\n{tab.get('note', '')}\n"


def figure(rows: list[dict], road_map, path: Path, episodes: list[int]) -> Path:
    """Trajectories on the map and speed profiles of ``episodes``, every policy against the human's."""
    os.environ.setdefault("MPLBACKEND", "Agg")
    import matplotlib.pyplot as plt
    from roundabout_env.kinematics import kinematics
    fig, axes = plt.subplots(2, len(episodes), figsize=(4.2 * len(episodes), 8), squeeze=False)
    for j, e in enumerate(episodes):
        ep = [r for r in rows if r["index"] == e]
        if not ep:
            continue
        ax, axv = axes[0, j], axes[1, j]
        for lane in road_map.lanelets.values():
            c = np.asarray(lane.centerline)
            ax.plot(c[:, 0], c[:, 1], color="0.85", lw=0.8, zorder=0)
        human = ep[0]["human_xy"]
        ax.plot(human[:, 0], human[:, 1], "k--", lw=2, label="human")
        axv.plot(np.arange(len(human)) * 0.1, kinematics(human).speed, "k--", lw=2, label="human")
        for r in ep:
            xy = r["xy"]
            ax.plot(xy[:, 0], xy[:, 1], lw=1.3, label=r["policy"])
            if len(xy) >= 3:
                axv.plot(np.arange(len(xy)) * 0.1, kinematics(xy).speed, lw=1.3, label=r["policy"])
        lo, hi = np.min(np.r_[human, *[r["xy"] for r in ep]], 0) - 10, np.max(np.r_[human, *[r["xy"] for r in ep]], 0) + 10
        ax.set_xlim(lo[0], hi[0]), ax.set_ylim(lo[1], hi[1]), ax.set_aspect("equal")
        ax.set_title(ep[0]["episode"], fontsize=9)
        axv.set_xlabel("t [s]"), axv.set_ylabel("speed [m/s]")
    # one legend below the panels: with ten policies it neither fits a title nor leaves a panel's lines visible
    handles, labels = axes[0, 0].get_legend_handles_labels()
    ncol = min(len(labels), 4)
    fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=8, frameon=False)
    fig.suptitle("closed loop: every policy against the human (dashed)")
    rows_of_legend = -(-len(labels) // ncol)
    fig.tight_layout(rect=(0, 0.03 * rows_of_legend + 0.01, 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def closed_loop_tables(studies, data_root: str | None, executor=None, progress: bool = True,
                       max_episodes: int | None = None) -> tuple[str, dict]:
    """``smirl compare --closed-loop``: every method's reward (the free protocol's, else the first run) in
    the same planner on the whole drives of each kind's test egos of its seen roundabout, reactive agents."""
    md, tables = "", {}
    for kind in dict.fromkeys(s.kind for s in studies):
        group = [s for s in studies if s.kind == kind]
        study = next((s for s in group if s.protocol == "free"), group[0])
        rewards = {m: str(f) for m, f in study.reward_files.items()}
        if not rewards:
            continue
        config = DriveConfig(data_root=data_root, scenario=study.scenario, kind=kind)
        n = episode_count(config)
        episodes = list(range(n if max_episodes is None else min(n, max_episodes)))
        policies = [PolicySpec("planner", m) for m in rewards]
        rows = drive(config, policies, rewards, episodes, executor, progress, scoring=rewards.get("SMIRL"))
        tab = table(summary(rows))
        tables[f"closed-loop-{kind.lower()}"] = tab
        md += "\n\n" + markdown(tab, f"Closed loop, {kind}: every method's {study.protocol} reward in the SMIRL "
                                      f"planner on {study.scenario}'s {len(episodes)} {kind} test drives (reactive agents)")
    return md, tables


def json_rows(rows: list[dict]) -> list[dict]:
    """Rows without the positions (the JSON keeps the figures, not the trajectories)."""
    return [{k: v for k, v in r.items() if k not in ("xy", "human_xy")} for r in rows]


def config_dict(config: DriveConfig) -> dict:
    return asdict(config)
