"""Registration of SMIRLRoundabout-v0 with Gymnasium.

Gymnasium >= 1.0 no longer loads ``gymnasium.envs`` plugin entry points (the
pyproject declares one for older versions and other tools), so the env is
registered when ``roundabout_env`` is imported (its ``__init__`` calls
:func:`register_envs`), or on demand with
``gymnasium.make("roundabout_env:SMIRLRoundabout-v0")``, which imports the module first.
"""
from __future__ import annotations

import gymnasium

ENV_ID = "SMIRLRoundabout-v0"
ENTRY_POINT = "roundabout_env.env.roundabout:SMIRLRoundaboutEnv"


def register_envs() -> None:
    """Register ``SMIRLRoundabout-v0`` (idempotent)."""
    if ENV_ID in gymnasium.registry:
        return
    # no TimeLimit wrapper: the env truncates at the demonstration's horizon itself
    gymnasium.register(id=ENV_ID, entry_point=ENTRY_POINT, max_episode_steps=None)
