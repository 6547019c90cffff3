"""Registration of ``SMIRLRoundabout-v0`` with Gymnasium: :func:`register_envs` adds the id to Gymnasium's
registry (idempotent), and importing ``roundabout_env`` calls it.

Gymnasium >= 1.0 no longer loads ``gymnasium.envs`` plugin entry points, so the env is registered when
``roundabout_env`` is imported, or on demand with ``gymnasium.make("roundabout_env:SMIRLRoundabout-v0")``,
which imports the package first. The entry point is a string naming the factory that wires the defaults
(the demonstrations and the SMIRL sampler, :mod:`irl.rl.environment`): Gymnasium resolves it only at
``make`` time, so this package stays below ``irl``.
"""
from __future__ import annotations

import gymnasium

ENV_ID = "SMIRLRoundabout-v0"
ENTRY_POINT = "irl.rl.environment:make_env"   # resolved by gymnasium.make, not imported here


def register_envs() -> None:
    """Register ``SMIRLRoundabout-v0`` (idempotent)."""
    if ENV_ID in gymnasium.registry:
        return
    # no TimeLimit wrapper: the env truncates at the demonstration's horizon itself
    gymnasium.register(id=ENV_ID, entry_point=ENTRY_POINT, max_episode_steps=None)
