"""``smirl cache info`` and ``smirl cache clear``: where the cache is, what it holds, and emptying it."""
from __future__ import annotations

from roundabout_env.cache import KINDS, cache_info, clear_cache


def register(sub) -> None:
    p = sub.add_parser("cache", help="the on-disk cache ($SMIRL_CACHE): its location and size, or clear it")
    csub = p.add_subparsers(dest="action", required=True)
    i = csub.add_parser("info", help="location, entries and size per kind")
    i.set_defaults(func=info, json=None)
    c = csub.add_parser("clear", help="remove cached entries (all kinds, or one)")
    c.add_argument("--kind", choices=KINDS, default=None, help="only this kind (default: every kind)")
    c.set_defaults(func=clear, json=None)


def _mb(n: int) -> str:
    return f"{n / 1e6:.1f} MB"


def info(args) -> dict:
    res = cache_info()
    print(f"cache: {res['location']}")
    for kind, k in res["kinds"].items():
        tmp = f", {k['temporary']} temporary files of interrupted runs" if k["temporary"] else ""
        per = f", {_mb(k['bytes'] // k['entries'])} per entry" if k["entries"] else ""
        print(f"  {kind}: {k['entries']} entries, {_mb(k['bytes'])}{per}{tmp}")
    return res


def clear(args) -> dict:
    removed = clear_cache((args.kind,) if args.kind else KINDS)
    print("removed " + ", ".join(f"{n} {kind} files" for kind, n in removed.items()))
    return {"removed": removed}
