"""``smirl train``: learn a SMIRL reward on a split and save it as JSON."""
from __future__ import annotations

from pathlib import Path

from irl.commands import add_common, add_config_options, config_overrides, one_scenario


def register(sub) -> None:
    p = sub.add_parser("train", help="learn a SMIRL reward from a split and save it (JSON)")
    add_common(p)
    p.add_argument("--kind", choices=("NID", "ID"), default="NID")
    p.add_argument("--split", choices=("train", "fit", "val", "test", "reserve", "all"), default="train",
                   help="train (the paper's, default), fit/val (its validation carve-out), test, reserve or all")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("-o", "--output", type=Path, default=Path("reward.json"))
    add_config_options(p)
    p.set_defaults(func=train)


def train(args) -> dict:
    from irl.data.demonstrations import load_demonstrations
    from irl.learning.pipeline import learn_reward
    from irl.learning.smirl import SMIRLConfig
    from roundabout_env.configs import merge_config

    ds, name = one_scenario(args)
    names = [name]
    dset = load_demonstrations(ds, name, args.kind, progress=not args.quiet)
    demos = dset.split(args.split)
    if not demos:
        raise ValueError(f"no {args.kind} demonstrations in split {args.split!r} of {names[0]}")
    over = config_overrides(args, ("SMIRL",))
    smirl = merge_config(SMIRLConfig(), over["methods"].get("SMIRL"), "SMIRL")
    reward, history = learn_reward(demos, sampler=over["sampler"], smirl=smirl, redistribution=over["redistribution"],
                                   seed=args.seed, progress=not args.quiet, road_maps={name: ds.load_map(name)},
                                   metadata={"data_root": str(ds.root), "scenario": names[0], "kind": args.kind,
                                             "split": args.split})
    reward.save(args.output)
    w = reward.normalized_weights()
    print(f"{args.kind} on {names[0]} ({len(demos)} {args.split} demonstrations): "
          f"{history.iterations} iterations, {history.wall_time * 1e3:.0f} ms fit, "
          f"{reward.metadata['sampling_seconds']:.1f} s sampling")
    # normalized_weights scales by a_lon, or by the largest weight where a_lon's is 0 (Table III's rule)
    unit = "a_lon = 1" if w.get("a_lon") == 1.0 else "the largest = 1, a_lon being 0"
    print(f"weights ({unit}): " + ", ".join(f"{k} {v:.3g}" for k, v in w.items()))
    print(f"wrote {args.output}")
    return {"reward": reward.to_dict(), "fit": history.to_dict(), "output": str(args.output)}
