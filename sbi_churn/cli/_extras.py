"""The optional extras that the commands playing with a PPO policy need (``table2``,
``train-ppo``)."""

from __future__ import annotations


def require_agents(purpose: str) -> None:
    """Raise the missing-extra error, naming ``purpose``, unless torch and the game import."""
    from ..tables.errors import require

    # torch first: the agents extra brings the game too, so one install fixes both.
    require("torch", "agents", purpose)
    require("pymunk", "game", purpose)
