"""The whole-dataset study of ``smirl compare --all-files``: both kinds, trained on every roundabout of the
root that has enough demonstrations of the kind, scored on its test split and on every other roundabout.

Nothing here knows a scenario's name: the plan is made from the demonstration counts of whatever the root
holds, so a root with roundabouts never seen before works the same. :func:`plan_dataset` decides what runs
(and :meth:`DatasetPlan.describe` says it before any sampling); the command runs each (kind, training
roundabout) with :func:`irl.evaluation.experiments.run_protocols`, and :func:`dataset_tables` writes the
matrix "trained on x tested on" of every kind beside each study's own tables. A demonstration's samples
depend on its content, the sampler config and the seed, not on the role it plays, so a roundabout's
demonstrations are sampled once per protocol and seed whether they are trained on or unseen.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from irl.sampler.config import PROTOCOL_LABELS

# Fewer demonstrations than this give a test split of about seven or less at the paper's proportions:
# too few to say how a reward trained there does, so such a roundabout is only an unseen set.
MIN_TRAINING_DEMONSTRATIONS = 20


@dataclass(frozen=True, eq=False)
class TrainingRoundabout:
    """One (kind, training roundabout) of the plan: its demonstration set and the unseen sets it is scored on."""

    kind: str
    scenario: str
    dset: object                     # irl.data.demonstrations.DemonstrationSet
    unseen: dict[str, list]          # every other roundabout with demonstrations of the kind: all of them

    @property
    def sizes(self) -> tuple[int, int]:
        return len(self.dset.split("train")), len(self.dset.split("test"))


@dataclass(frozen=True, eq=False)
class DatasetPlan:
    kinds: tuple[str, ...]
    counts: dict[str, dict[str, int]]     # kind -> scenario -> demonstrations (those with at least one)
    trained: tuple[TrainingRoundabout, ...]
    skipped: dict[str, str] = field(default_factory=dict)   # "kind:scenario" -> why it has no demonstrations
    min_demonstrations: int = MIN_TRAINING_DEMONSTRATIONS

    def to_sample(self) -> dict[str, int]:
        """Demonstrations sampled per protocol and seed, by kind: each one once, whatever its roles."""
        out = {}
        for kind in self.kinds:
            keys = set()
            for t in self.trained:
                if t.kind == kind:
                    keys |= {d.key for split in ("train", "test") for d in t.dset.split(split)}
                    keys |= {d.key for demos in t.unseen.values() for d in demos}
            out[kind] = len(keys)
        return out

    def describe(self, protocols: Sequence[str], seeds: Sequence[int], methods: Sequence[str]) -> str:
        """What the run will do, before it does it."""
        runs = len(self.trained) * len(protocols) * len(seeds)
        lines = [f"Whole dataset: {len(self.trained)} (kind, training roundabout) × {len(protocols)} protocol(s) "
                 f"({', '.join(protocols)}) × {len(seeds)} seed(s) ({', '.join(map(str, seeds))}) = {runs} studies "
                 f"of {', '.join(methods)}; a roundabout trains a kind from {self.min_demonstrations} "
                 "demonstrations of it, every other one with demonstrations is an unseen set."]
        sample = self.to_sample()
        for kind in self.kinds:
            have = ", ".join(f"{s} {n}" for s, n in self.counts[kind].items()) or "none"
            lines.append(f"- {kind}: demonstrations {have}; sampled per protocol and seed: {sample[kind]}")
            for t in self.trained:
                if t.kind == kind:
                    n_train, n_test = t.sizes
                    unseen = ", ".join(f"{u} ({len(v)})" for u, v in t.unseen.items()) or "none"
                    lines.append(f"  - trained on {t.scenario} ({n_train} train / {n_test} test), unseen: {unseen}")
            few = [s for s, n in self.counts[kind].items() if n < self.min_demonstrations]
            if few:
                lines.append(f"  - too few to train on (only unseen): {', '.join(few)}")
        if self.skipped:
            lines.append("- no demonstrations: " + "; ".join(f"{k} ({v})" for k, v in self.skipped.items()))
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {"kinds": list(self.kinds), "counts": self.counts, "min_demonstrations": self.min_demonstrations,
                "trained": [{"kind": t.kind, "scenario": t.scenario, "train": t.sizes[0], "test": t.sizes[1],
                             "unseen": {u: len(v) for u, v in t.unseen.items()}} for t in self.trained],
                "skipped": dict(self.skipped), "to_sample_per_protocol_and_seed": self.to_sample()}


def plan_dataset(scenarios: Sequence[str], kinds: Sequence[str], load: Callable[[str, str], object],
                 min_demonstrations: int = MIN_TRAINING_DEMONSTRATIONS) -> DatasetPlan:
    """The plan over ``scenarios`` (any names): ``load(scenario, kind)`` gives its DemonstrationSet, or raises
    DataError / ValueError for a map that has none (not a roundabout). Every roundabout with at least
    ``min_demonstrations`` of a kind trains it; every other roundabout with demonstrations of it is unseen."""
    from roundabout_env.errors import DataError
    if min_demonstrations < 2:
        raise ValueError(f"min_demonstrations must be at least 2 (a training and a test demonstration), "
                         f"got {min_demonstrations}")
    sets, counts, skipped = {}, {}, {}
    for kind in kinds:
        counts[kind] = {}
        for name in scenarios:
            try:
                dset = load(name, kind)
            except (DataError, ValueError) as e:   # a map that is not a roundabout has no demonstrations
                skipped[f"{kind}:{name}"] = str(e)
                continue
            if not len(dset):
                skipped[f"{kind}:{name}"] = f"no {kind} demonstrations under the Foundation rules"
                continue
            sets[kind, name], counts[kind][name] = dset, len(dset)
    trained = tuple(TrainingRoundabout(kind, name, dset, {u: sets[k, u].demos for (k, u) in sets
                                                          if k == kind and u != name})
                    for (kind, name), dset in sets.items() if len(dset) >= min_demonstrations)
    if not trained:
        have = "; ".join(f"{k}: " + (", ".join(f"{s} {n}" for s, n in c.items()) or "none") for k, c in counts.items())
        raise ValueError(f"--all-files: no roundabout has {min_demonstrations} demonstrations of "
                         f"{' or '.join(kinds)} to train on ({have})")
    return DatasetPlan(tuple(kinds), counts, trained, skipped, min_demonstrations)


def groups(studies: Sequence) -> dict[tuple[str, str], list]:
    """Studies by (kind, training roundabout), in the order given (the plan's, then the protocols')."""
    out: dict[tuple[str, str], list] = {}
    for s in studies:
        out.setdefault((s.kind, s.scenario), []).append(s)
    return out


def _cell(values: list[float], spread: float | None) -> str:
    """mean ± std over seeds; with one seed, ± the std over demonstrations (``spread``)."""
    if len(values) > 1:
        return f"{np.mean(values):.3g} ± {np.std(values):.2g}"
    return f"{values[0]:.3g}" + (f" ± {spread:.2g}" if spread is not None else "")


def matrix_table(kind: str, runs: dict[int, list], counts: dict[str, int]) -> str:
    """One row per (training roundabout, protocol, method); per roundabout of ``kind`` its MED and
    log-likelihood per demonstration: on its test split where it was trained on, on all its demonstrations
    where it is unseen."""
    seeds = list(runs)
    tested = list(counts)
    header = ["trained on", "protocol", "method",
              *(f"MED {u}" for u in tested), *(f"log-lik./demo {u}" for u in tested)]
    rows = []
    for i, first in enumerate(runs[seeds[0]]):
        if first.kind != kind:
            continue
        per_seed = [runs[s][i] for s in seeds]
        for m in first.seen:
            med, ll = [], []
            for u in tested:
                evs = [st.seen[m] if u == st.scenario else st.unseen.get(u, {}).get(m) for st in per_seed]
                if any(ev is None for ev in evs):
                    med.append("-")
                    ll.append("-")
                    continue
                mark = " (test)" if u == first.scenario else ""
                med.append(_cell([float(ev.med.mean()) for ev in evs], float(evs[0].med.std())) + mark)
                ll.append(_cell([float(ev.log_likelihood.mean()) for ev in evs], None) + mark)
            rows.append([f"{first.scenario} ({first.counts['train']})", PROTOCOL_LABELS[first.protocol].split(":")[0],
                         m, *med, *ll])
    over = (f"mean ± std over seeds {', '.join(map(str, seeds))} of each seed's mean over the demonstrations"
            if len(seeds) > 1 else f"seed {seeds[0]}: mean ± std over the demonstrations")
    demos = ", ".join(f"{u} {n}" for u, n in counts.items())
    return (f"**{kind} over the whole dataset: trained on each roundabout (training demonstrations), tested on "
            f"each** ({demos} demonstrations; \"(test)\": its own test split, else all its demonstrations). MED of "
            f"the highest-reward sample and log-likelihood per demonstration, {over}.\n\n"
            + "\n".join(["| " + " | ".join(header) + " |", "| " + " | ".join(["---"] * len(header)) + " |",
                         *("| " + " | ".join(map(str, r)) + " |" for r in rows)]))


def dataset_tables(plan: DatasetPlan, runs: dict[int, list], description: str) -> str:
    """The plan, the matrix of each kind, then each (kind, training roundabout)'s own tables (the first
    seed's) under a heading that names it, with its mean ± std over seeds when there are several."""
    from irl.evaluation import tables
    parts = ["## Whole dataset\n\n" + description]
    parts += [matrix_table(kind, runs, plan.counts[kind]) for kind in plan.kinds
              if any(t.kind == kind for t in plan.trained)]
    seeds = list(runs)
    for (kind, scenario), studies in groups(runs[seeds[0]]).items():
        parts.append(f"## {kind} trained on {scenario}\n\n" + tables.all_tables(studies))
        if len(seeds) > 1:
            index = [i for i, s in enumerate(runs[seeds[0]]) if (s.kind, s.scenario) == (kind, scenario)]
            parts.append(tables.seeds_table({seed: [runs[seed][i] for i in index] for seed in seeds}))
    return "\n\n".join(parts)
