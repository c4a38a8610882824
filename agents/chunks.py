"""Chunks of runs, the unit a worker plays and the runner saves, and each run's seed.

A separate module so that both backends (the local pool of :mod:`.runner` and
:mod:`.ray_backend`) import it without importing each other.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from .players import AgentSpec, play_run

__all__ = ["Chunk", "play_chunk", "run_seed"]


def run_seed(level: int, agent: str, run: int) -> int:
    """The seed of run ``run`` of ``agent`` on ``level``: a 32-bit draw of a ``SeedSequence``
    whose entropy is ``(level, run, sha256(agent))``; stable across processes and versions."""
    agent_code = int.from_bytes(hashlib.sha256(agent.encode()).digest()[:8], "little")
    state = np.random.SeedSequence([int(level), int(run), agent_code]).generate_state(1)
    return int(state[0])


@dataclass(frozen=True)
class Chunk:
    """Runs ``runs`` of one ``level``: the unit of work and of saving."""

    level: int
    runs: tuple[int, ...]


def play_chunk(spec: AgentSpec, level: int, runs: tuple[int, ...]) -> list[dict]:
    """Play the runs of one chunk; Runs-table rows with ``agent`` and ``run`` filled in."""
    rows = []
    for run in runs:
        row = play_run(spec, level, run_seed(level, spec.name, run))
        rows.append({"agent": spec.name, "run": int(run), **row})
    return rows
