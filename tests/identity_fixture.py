"""Digests of a short synthetic study (sample arrays, features and printed tables), to prove that speed work
leaves every result as it was.

    SMIRL_CACHE=/tmp/x PYTHONPATH=$PWD python tests/identity_fixture.py --write   # (re)write the fixture

The committed fixture ``tests/data/identity_digests.json`` was written by the code before each round of speed
work (the last rewrite: the ID station band of 0.5 m, before the sampler's single-index filters and stored-set
hand-back; those reproduce the previous fixture exactly with ``interaction_goal_tolerance=None``);
``tests/test_identity.py`` recomputes the digests and compares. Two digests per array: ``exact``
(every bit, what the speed work was checked against on the machine that wrote the fixture) and ``rounded``
(to 1e-8: what the test compares, robust to another CPU's last-bit differences in libm).
"""
from __future__ import annotations

import os

# one BLAS / torch thread: a multi-threaded reduction may change the fit's last bits, and the exact digests with it
os.environ.setdefault("OMP_NUM_THREADS", "1")
import argparse
import hashlib
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

FIXTURE = Path(__file__).resolve().parent / "data" / "identity_digests.json"
SIZES = {"NID": (6, 3), "ID": (8, 4)}   # (train, test) demonstrations of each synthetic kind
SAMPLE_ARRAYS = ("s", "speed", "accel", "xy", "heading", "decision", "path_index", "suggestion_index",
                 "suggested_s", "suggested_speed", "suggested_xy", "paths_xy")


def _digest(a, decimals: int | None = None) -> str:
    a = np.asarray(a)
    if decimals is not None and a.dtype.kind == "f":
        a = np.round(a, decimals) + 0.0   # + 0.0: -0.0 and 0.0 hash alike
    return hashlib.sha256(np.ascontiguousarray(a).tobytes() + str(a.dtype).encode() + str(a.shape).encode()).hexdigest()[:16]


def _pair(a) -> dict:
    return {"exact": _digest(a), "rounded": _digest(a, 8)}


def compute() -> dict:
    """The digests of the short study, per kind and protocol, with the tables' text (times left out)."""
    from irl.data.demonstrations import load_demonstrations
    from irl.executor import ExecutorConfig
    from irl.evaluation.experiments import ExperimentConfig, run_study
    from irl.evaluation.tables import generalization_table, main_table, redistribution_table, weights_table
    from irl.learning.sample_features import RedistributionConfig
    from irl.sampler import SamplerConfig, sample_split
    from roundabout_env.synthetic import SYNTHETIC_SCENARIO, UNSEEN_SCENARIO, default_root

    out = {}
    root = default_root()
    for kind, (n_train, n_test) in SIZES.items():
        ds = load_demonstrations(root, SYNTHETIC_SCENARIO, kind, progress=False)
        train, test = ds.split("train")[:n_train], ds.split("test")[:n_test]
        unseen = {UNSEEN_SCENARIO: load_demonstrations(root, UNSEEN_SCENARIO, kind, progress=False).demos[:3]}
        for goal in ("station", "free"):
            sampler = SamplerConfig().replace(goal=goal)
            cfg = ExperimentConfig(sampler=sampler, redistribution=RedistributionConfig(n_samples=200),
                                   executor=ExecutorConfig(workers=1))
            with tempfile.TemporaryDirectory() as fresh:   # sampled afresh; the study reads them back from it
                old, os.environ["SMIRL_CACHE"] = os.environ.get("SMIRL_CACHE"), fresh
                try:
                    sets = sample_split(train + test + unseen[UNSEEN_SCENARIO], sampler, seed=0, workers=1,
                                        progress=False)
                    res = run_study(kind, SYNTHETIC_SCENARIO, train, test, unseen, cfg, progress=False,
                                    log=lambda s: None)
                finally:
                    os.environ.pop("SMIRL_CACHE") if old is None else os.environ.update(SMIRL_CACHE=old)
            samples = {k: {a: _pair(getattr(ss, a)) for a in SAMPLE_ARRAYS} for k, ss in sets.items()}
            tables = "\n\n".join(t for t in (main_table(res), redistribution_table(res), weights_table([res]),
                                             generalization_table([res])) if t)
            out[f"{kind}/{goal}"] = {"samples": samples,
                                     "test_features": _pair(np.nan_to_num(res.test.f_samples, nan=-1.0)),
                                     "test_xy": _pair(np.concatenate([np.ravel(x) for x in res.test.xy_samples])),
                                     "theta": _pair(res.rewards["SMIRL"].theta_array),
                                     "tables": tables}
    return out


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--write", action="store_true", help=f"write {FIXTURE.name} (else compare with it)")
    args = p.parse_args(argv)
    got = compute()
    if args.write:
        FIXTURE.parent.mkdir(parents=True, exist_ok=True)
        FIXTURE.write_text(json.dumps(got, indent=1, sort_keys=True, ensure_ascii=False) + "\n")
        print(f"wrote {FIXTURE}")
        return
    want = json.loads(FIXTURE.read_text())
    bad = [f"{study} {what}" for study in want for what, x in _leaves(want[study]) if x != dict(_leaves(got[study])).get(what)]
    print("exact / rounded / tables identical" if not bad else "differ: " + "; ".join(bad[:20]))
    sys.exit(1 if bad else 0)


def _leaves(d, prefix=""):
    for k, v in d.items():
        if isinstance(v, dict) and not ({"exact", "rounded"} >= set(v)):
            yield from _leaves(v, f"{prefix}{k}/")
        else:
            yield f"{prefix}{k}", v


if __name__ == "__main__":
    main()
