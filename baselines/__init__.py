"""Baselines behind the same trainer seam as SMIRL (irl.learning.trainer): CIOC and Opt-IRL.

Registered through the ``smirl.methods`` entry points of pyproject.toml; :func:`register` does it by hand
where the package is not installed from this tree.
"""
from __future__ import annotations


def register() -> None:
    """Register CIOC and Opt-IRL with the method registry (what the entry points do once installed)."""
    from baselines.cioc import make_cioc
    from baselines.opt_irl import make_opt_irl
    from irl.learning.trainer import register_method
    register_method("CIOC", make_cioc)
    register_method("Opt-IRL", make_opt_irl)
