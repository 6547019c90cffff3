"""Learn a SMIRL reward from demonstrations, train PPO on it in SMIRLRoundabout-v0, compare with the logged drivers.

    PYTHONPATH=$PWD python examples/train_rl_on_learned_reward.py                       # synthetic roundabout
    PYTHONPATH=$PWD python examples/train_rl_on_learned_reward.py --data-root ../shared/interaction \\
        --scenario DR_USA_Roundabout_FT --episodes ID --timesteps 20000

1. SMIRL weights from the training demonstrations (irl.learning.pipeline.learn_reward: sampling, re-distribution, fit).
2. PPO (stable-baselines3) on SMIRLRoundabout-v0 whose reward is the learned one (LearnedRewardWrapper),
   several environments in a SubprocVecEnv. Default action space: ``proposal``, Discrete(K) choices among
   the SMIRL sampler's feasible trajectories from the current state every second, with their features in
   the observation; ``--action continuous`` learns acceleration and steering instead. The wrapper adds
   the env's collision / off-road / progress terms, scaled so that crashing never pays (the learned reward
   does not know about crashes; ``--no-safety`` drops them).
3. Evaluation on the test demonstrations against the logged drivers: collision and off-road rates, ADE /
   FDE to the human trajectory, the driven features and the learned return, for the trained policy and
   the baselines (the log-replaying ego, an untrained policy: uniform random choices / actions).
4. A GIF of one episode of the trained policy and a PNG frame (rgb_array rendering), a results table on
   stdout and everything in ``<out>/results.json``.
"""
from __future__ import annotations

import os

os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")
os.environ.setdefault("OMP_NUM_THREADS", "1")   # one BLAS thread per process: the vector envs parallelise

import argparse
import json
import time
import warnings
from pathlib import Path

import gymnasium
import numpy as np

import roundabout_env  # noqa: F401  (registers SMIRLRoundabout-v0)
from roundabout_env.features import NID_FEATURES, FeatureContext, feature_array

ENV_ID = "SMIRLRoundabout-v0"


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data-root", default=None, help="INTERACTION root (default: the embedded synthetic roundabout)")
    ap.add_argument("--scenario", default="DR_USA_Roundabout_FT", help="scenario under --data-root")
    ap.add_argument("--episodes", default="NID", choices=("NID", "ID"))
    ap.add_argument("--action", default="proposal", choices=("proposal", "continuous"))
    ap.add_argument("--timesteps", type=int, default=16384, help="PPO environment steps (all envs together)")
    ap.add_argument("--agents", default="log", choices=("log", "idm", "log_then_idm"),
                    help="other agents: replayed (default: the sampler's proposals avoid their logged future), "
                         "IDM, or replayed until the ego comes close (IDM agents do not yield at merges)")
    ap.add_argument("--n-envs", type=int, default=2)
    ap.add_argument("--max-demos", type=int, default=None, help="use at most this many training demonstrations")
    ap.add_argument("--eval-episodes", type=int, default=None, help="test episodes per policy (default: all)")
    ap.add_argument("--no-safety", action="store_true",
                    help="train on the learned reward alone, without the wrapper's collision / off-road / progress "
                         "terms (irl.rl.wrappers.SafetyTerms)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="runs/train_rl_on_learned_reward")
    return ap.parse_args(argv)


def env_config(args, split: str) -> dict:
    cfg = {"episodes": args.episodes, "split": split, "order": "random" if split == "train" else "sequential",
           "action": {"type": args.action}, "agents": {"mode": args.agents}}
    if args.data_root is not None:
        cfg.update(data_root=str(args.data_root), scenario=args.scenario)
    return cfg


def make_env_fn(args, reward, split: str, data, render_mode=None):
    """A factory of the wrapped env on the demonstrations of ``split`` (loaded once here, not per worker)."""
    from irl.rl.wrappers import LearnedRewardWrapper
    road_map, demos = data["road_map"], data[split]

    def make():
        env = gymnasium.make(ENV_ID, config=env_config(args, split), render_mode=render_mode,
                             demonstrations=demos, road_map=road_map)
        return LearnedRewardWrapper(env, reward, safety=not args.no_safety)
    return make


def load_data(args):
    """The chosen data: (dataset, scenario, its demonstrations of ``args.episodes``) — the embedded
    synthetic roundabout unless ``args.data_root`` is given."""
    from irl.data.demonstrations import load_demonstrations
    from roundabout_env.dataset import InteractionDataset
    if args.data_root is None:
        from roundabout_env.synthetic import SYNTHETIC_SCENARIO, default_root
        root, scenario = default_root(), SYNTHETIC_SCENARIO
    else:
        root, scenario = Path(args.data_root), args.scenario
    ds = InteractionDataset(root)
    return ds, scenario, load_demonstrations(ds, scenario, kind=args.episodes)


def learn(args):
    """SMIRL weights on the training demonstrations of the chosen data."""
    from roundabout_env.features import ID_FEATURES
    from irl.learning.pipeline import learn_reward
    ds, scenario, dset = load_data(args)
    root = ds.root
    train = dset.split("train")[: args.max_demos]
    test = dset.split("test") or dset.split("train")
    if not train:
        raise SystemExit(f"no {args.episodes} training demonstrations in {scenario} under {root}")
    names = ID_FEATURES if args.episodes == "ID" else NID_FEATURES
    reward, history = learn_reward(train, names=names, seed=args.seed, progress=True)
    return reward, history, {"train": train, "test": test, "road_map": ds.load_map(scenario)}, scenario


def evaluate(env, policy, n_episodes: int, reward, seed: int) -> dict:
    """Run ``policy(env, obs) -> action`` on the first ``n_episodes`` episodes (sequential order)."""
    rows = []
    obs, _ = env.reset(seed=seed)
    for ep in range(n_episodes):
        if ep:
            obs, _ = env.reset(options={"episode": ep})
        else:
            obs, _ = env.reset(seed=seed, options={"episode": 0})
        u = env.unwrapped
        ret, done = 0.0, False
        while not done:
            obs, r, term, trunc, info = env.step(policy(env, obs))
            ret += info.get("learned_reward", r)   # the learned reward alone, without the safety terms
            done = term or trunc
        m = info["metrics"]
        demo = u.demonstration
        names = tuple(m.get("features", {}))
        human = feature_array(demo.xy, FeatureContext.of(demo), names) if names else np.zeros(0)
        rows.append({"episode": ep, "demonstration": demo.key, "learned_return": ret,
                     "learned_per_step": ret / max(m["steps"], 1), **{k: m[k] for k in (
            "collision", "offroad", "reached_goal", "progress", "ade", "fde", "steps", "termination")},
            "features": m.get("features", {}), "human_features": dict(zip(m.get("features", {}), human.tolist()))})
    agg = {k: float(np.mean([r[k] for r in rows])) for k in ("collision", "offroad", "reached_goal", "progress",
                                                             "ade", "fde", "learned_return", "learned_per_step")}
    names = list(rows[0]["features"]) if rows else []
    agg["features"] = {n: float(np.mean([r["features"][n] for r in rows])) for n in names}
    agg["human_features"] = {n: float(np.mean([r["human_features"][n] for r in rows])) for n in names}
    return {"summary": agg, "episodes": rows}


def greedy_policy(reward):
    """Without RL: the proposal whose own features score best under the learned reward (one-step look-ahead)."""
    from roundabout_env.env.actions import PROPOSAL_FEATURES
    cols = [PROPOSAL_FEATURES.index(n) for n in reward.names if n in NID_FEATURES]
    names = [n for n in reward.names if n in NID_FEATURES]
    sub = type(reward)(names=names, theta=[reward.theta[reward.names.index(n)] for n in names],
                       scales=[reward.scales[reward.names.index(n)] for n in names])

    def policy(env, obs):
        p = obs["proposals"]
        score = sub(np.expm1(p[:, cols]).astype(float))   # the observation holds log(1 + feature)
        return int(np.argmax(np.where(p[:, 0] > 0, score, -np.inf)))
    return policy


def record(env, policy, path_gif: Path, path_png: Path, seed: int, max_frames: int = 150) -> int:
    import imageio.v2 as imageio
    obs, _ = env.reset(seed=seed, options={"episode": 0})
    frames = [env.render()]
    done = False
    while not done and len(frames) < max_frames:
        obs, _, term, trunc, _ = env.step(policy(env, obs))
        frames.append(env.render())
        done = term or trunc
    imageio.mimsave(path_gif, frames[::2], duration=0.2, loop=0)   # every other frame: 5 fps, real time
    imageio.imwrite(path_png, frames[len(frames) // 2])
    return len(frames)


def main(argv=None) -> dict:
    args = parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()

    print("== 1. SMIRL reward")
    t0 = time.perf_counter()
    reward, history, data, scenario = learn(args)
    train, test = data["train"], data["test"]
    t_learn = time.perf_counter() - t0
    print(f"   {len(train)} demonstrations of {scenario}, {history.iterations} iterations, {t_learn:.1f} s; "
          f"weights (a_lon = 1): " + ", ".join(f"{k} {v:.3g}" for k, v in reward.normalized_weights().items()))
    reward.save(out / "reward.json")

    print(f"== 2. PPO, {args.timesteps} steps, {args.n_envs} envs, {args.action} actions")
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize
    vec_cls = SubprocVecEnv if args.n_envs > 1 else DummyVecEnv
    venv = make_vec_env(make_env_fn(args, reward, "train", data), n_envs=args.n_envs, seed=args.seed, vec_env_cls=vec_cls)
    # the summed per-step learned reward is N R(xi), thousands per episode: PPO sees it rescaled
    venv = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=0.99)
    policy_name = "MultiInputPolicy" if args.action == "proposal" else "MlpPolicy"
    n_steps = 256 if args.action == "proposal" else 512
    model = PPO(policy_name, venv, n_steps=n_steps, batch_size=128, n_epochs=5, gamma=0.99, learning_rate=3e-4,
                seed=args.seed, device="cpu", verbose=0)
    untrained = PPO(policy_name, venv, seed=args.seed + 1, device="cpu", verbose=0)   # the untrained baseline
    from stable_baselines3.common import callbacks
    progress_bar = callbacks.tqdm is not None   # SB3's progress bar needs tqdm and rich (tqdm.rich)
    if not progress_bar:
        warnings.warn("tqdm.rich is not importable (is rich installed?): training without the progress bar")
    t0 = time.perf_counter()
    model.learn(total_timesteps=args.timesteps, progress_bar=progress_bar)
    t_train = time.perf_counter() - t0
    venv.close()
    model.save(out / "ppo")
    print(f"   {t_train:.1f} s ({args.timesteps / t_train:.0f} steps/s)")

    print("== 3. Evaluation on the test demonstrations")
    n_eval = min(args.eval_episodes or len(test), len(test))
    trained = lambda env, obs: model.predict(obs, deterministic=True)[0]          # noqa: E731
    random_policy = lambda env, obs: untrained.predict(obs, deterministic=False)[0]  # noqa: E731
    results = {}
    replay = lambda env, obs: env.unwrapped.log_action()                        # noqa: E731
    runs = [("PPO on learned reward", trained, args.action, args.agents),
            ("untrained policy", random_policy, args.action, args.agents)]
    if args.action == "proposal":
        runs.append(("greedy on learned reward", greedy_policy(reward), "proposal", args.agents))
    for name, policy, action, agents in (*runs,
                                         ("log replay (human)", replay, "continuous", args.agents),
                                         ("log replay, log agents", replay, "continuous", "log")):
        if name == "log replay, log agents" and args.agents == "log":
            continue
        env = make_env_fn(argparse.Namespace(**{**vars(args), "action": action, "agents": agents}), reward, "test", data)()
        t0 = time.perf_counter()
        results[name] = evaluate(env, policy, n_eval, reward, args.seed)
        results[name]["seconds"] = time.perf_counter() - t0
        env.close()

    print("== 4. GIF and frame")
    env = make_env_fn(args, reward, "test", data, render_mode="rgb_array")()
    n_frames = record(env, trained, out / "episode.gif", out / "frame.png", args.seed)
    env.close()

    header = f"{'policy':24s} {'collision':>9s} {'off-road':>8s} {'goal':>5s} {'ADE m':>6s} {'FDE m':>6s} " \
             f"{'return':>8s} {'/step':>6s}  features (mean)"
    print(header)
    for name, res in results.items():
        s = res["summary"]
        feats = ", ".join(f"{k} {v:.2f}" for k, v in s["features"].items())
        print(f"{name:24s} {s['collision']:9.2f} {s['offroad']:8.2f} {s['reached_goal']:5.2f} {s['ade']:6.2f} "
              f"{s['fde']:6.2f} {s['learned_return']:8.0f} {s['learned_per_step']:6.1f}  {feats}")
    hf = next(iter(results.values()))["summary"]["human_features"]
    print(f"{'logged drivers (features)':24s} {'':>57s}  " + ", ".join(f"{k} {v:.2f}" for k, v in hf.items()))
    wall = time.perf_counter() - t_start
    report = {"args": vars(args), "scenario": scenario, "n_train_demos": len(train), "n_eval_episodes": n_eval,
              "reward": reward.to_dict(), "fit": {"iterations": history.iterations, "converged": history.converged},
              "seconds": {"learn_reward": t_learn, "ppo": t_train, "total": wall}, "timesteps": args.timesteps,
              "progress_bar": progress_bar, "results": results,
              "files": {"gif": str(out / "episode.gif"), "frame": str(out / "frame.png"), "gif_frames": n_frames}}
    (out / "results.json").write_text(json.dumps(report, indent=1, default=float))
    print(f"wall time {wall:.0f} s; GIF {out / 'episode.gif'}, frame {out / 'frame.png'}, "
          f"results {out / 'results.json'}")
    return report


if __name__ == "__main__":
    main()
