"""Markdown tables of a study beside the paper's figures."""
from __future__ import annotations

from irl.evaluation import paper
from roundabout_env.features import ID_FEATURES

# column labels: the feature names, with the paper's spelling of the interaction ones
LABEL = {**{n: n for n in ID_FEATURES}, "fut_dist": "fut_dis", "fut_int_dist": "fut_int_dis"}


def _pm(d, digits=3) -> str:
    if d is None:
        return "-"
    if isinstance(d, dict):
        return f"{d['mean']:.{digits}g} ± {d['std']:.2g}"
    return f"{d[0]:.{digits}g} ± {d[1]:.2g}"


def _row(cells) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def _table(header, rows) -> str:
    return "\n".join([_row(header), _row(["---"] * len(header)), *(_row(r) for r in rows)])


def main_table(res) -> str:
    """Tables I (NID) / II (ID): feature deviation, MED, ADE, FDE, wins, log-likelihood."""
    ref = paper.NID_TABLE if res.kind == "NID" else paper.ID_TABLE
    wins = res.wins(res.seen)["wins"]
    n = res.counts["test"]
    header = ["method", *(LABEL[f] for f in res.names), "MED (paper's)", "ADE m", "FDE m", f"wins /{n}", "log-lik."]
    rows = []
    for m, ev in res.seen.items():
        s = ev.summary()
        fd = s.get("feature_deviation") or {}
        rows.append([f"**{m}** (ours)", *(_pm(fd.get(f)) for f in res.names), _pm(s["med"]), _pm(s["ade"]),
                     _pm(s["fde"]), wins.get(m, "-") if wins.get(m) is not None else "-",
                     f"{s['log_likelihood']:.2f}"])
    for m, p in ref.items():
        rows.append([f"{m} (paper)", *(_pm(p.get(f)) for f in res.names), _pm(p["med"]), "-", "-",
                     p["wins"], f"{p['log_likelihood']:.2f}"])
    title = "Table I (NID)" if res.kind == "NID" else "Table II (ID)"
    return (f"**{title}: {res.scenario}, {res.counts['train']} train / {n} test.** Prediction = the "
            "highest-reward sample of each test demonstration; feature deviation |f_gt - f_pred| / f_gt; MED as the "
            "paper writes it, ||P_gt - P_pred||_2 / N (about ADE / sqrt(N)); log-likelihood summed over the test set.\n\n"
            + _table(header, rows))


def weights_table(studies) -> str:
    """Table III: learned weights, normalised so that a_lon = 1, and raw (per normalised feature)."""
    names = max((s.names for s in studies), key=len)
    header = ["", *(LABEL[f] for f in names)]
    rows = []
    for s in studies:
        for m, r in s.rewards.items():
            if hasattr(r, "normalized_weights"):
                w = r.normalized_weights()
                rows.append([f"{s.kind} {m} (ours, normalised)", *(f"{w[f]:.3g}" if f in w else "-" for f in names)])
                raw = dict(zip(r.names, r.theta_array))
                rows.append([f"{s.kind} {m} (ours, raw θ)", *(f"{raw[f]:.3g}" if f in raw else "-" for f in names)])
        p = paper.WEIGHTS[s.kind]
        rows.append([f"{s.kind} (paper)", *(p.get(f, "-") for f in names)])
    return ("**Table III: learned weights** (reward R = -θᵀ f/scale, θ ≥ 0; normalised: a_lon = 1 as the paper prints "
            "them, or the largest weight = 1 where a_lon is 0).\n\n" + _table(header, rows))


def generalization_table(studies) -> str:
    """Tables IV (MED) and V (log-likelihood) seen vs unseen."""
    header = ["method", "kind", "seen", "MED seen", "unseen", "MED unseen", "log-lik. seen", "log-lik. unseen",
              "log-lik. per demo seen / unseen"]
    rows = []
    for s in studies:
        for m, ev in s.seen.items():
            ss = ev.summary()
            if not s.unseen:
                rows.append([m, s.kind, s.scenario, _pm(ss["med"]), "(none)", "-", f"{ss['log_likelihood']:.2f}", "-", "-"])
            for u, evs in s.unseen.items():
                us = evs[m].summary()
                rows.append([m, s.kind, f"{s.scenario} ({s.counts['test']})", _pm(ss["med"]),
                             f"{u} ({evs[m].n_demonstrations})", _pm(us["med"]), f"{ss['log_likelihood']:.2f}",
                             f"{us['log_likelihood']:.2f}",
                             f"{ss['log_likelihood'] / s.counts['test']:.2f} / "
                             f"{us['log_likelihood'] / evs[m].n_demonstrations:.2f}"])
        for m, p in paper.GENERALIZATION.items():
            v = p[s.kind]
            rows.append([f"{m} (paper)", s.kind, "", v[0], "", v[1], v[2], v[3], "-"])
    return ("**Tables IV and V: generalization.** Trained on the seen scenario, tested on its test split and on "
            "unseen roundabouts (all their demonstrations).\n\n" + _table(header, rows))


def redistribution_table(res) -> str:
    """Tables VI (NID) / VII (ID): SMIRL with and without re-distribution, same test samples."""
    if not res.redistribution:
        return ""
    wins = res.wins(res.redistribution)["wins"]
    header = ["SMIRL", *(LABEL[f] for f in res.names), "MED (paper's)", "ADE m", f"wins /{res.counts['test']}", "log-lik."]
    rows = []
    for k, ev in res.redistribution.items():
        s = ev.summary()
        fd = s.get("feature_deviation") or {}
        rows.append([f"{k} re-distribution (ours)", *(_pm(fd.get(f)) for f in res.names), _pm(s["med"]),
                     _pm(s["ade"]), wins.get(k, "-"), f"{s['log_likelihood']:.2f}"])
    for k, v in paper.REDISTRIBUTION[res.kind].items():
        rows.append([f"{k} re-distribution (paper)", *("" for _ in res.names), v[0], "-", v[1], v[2]])
    title = "Table VI (NID)" if res.kind == "NID" else "Table VII (ID)"
    return (f"**{title}: with and without sample re-distribution** (without: a uniform random subset of the "
            "same size; both scored on the same re-distributed test samples).\n\n" + _table(header, rows))


def time_table(studies) -> str:
    header = ["kind", "sampling train s", "sampling test s", "sampling unseen s", "features + re-distribution s",
              *(f"training {m} s" for m in studies[0].rewards), "paper SMIRL (min, incl. sampling)"]
    rows = []
    for s in studies:
        t = s.times
        unseen = sum(v for k, v in t.items() if k.startswith("sampling_unseen"))
        rows.append([s.kind, f"{t['sampling_train']:.1f}", f"{t['sampling_test']:.1f}", f"{unseen:.1f}",
                     f"{t['features_and_redistribution']:.1f}",
                     *(f"{t[f'training_{m}']:.2f}" for m in s.rewards), paper.MINUTES[s.kind]["SMIRL"]])
    return "**Time** (sampling is cached on disk: a rerun reuses the samples).\n\n" + _table(header, rows)


def all_tables(studies) -> str:
    parts = []
    for s in studies:
        parts += [main_table(s), redistribution_table(s)]
    parts += [weights_table(studies), generalization_table(studies), time_table(studies)]
    return "\n\n".join(p for p in parts if p)
