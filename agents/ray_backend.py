"""Playtesting on Ray: one remote task per chunk (a level and a few of its runs).

On a cluster every node needs ``sbi-churn[agents]`` installed (and the PPO checkpoint at the
same path, for ``ppo`` and the DRL variants); then, from any machine that can reach the head::

    ray start --head                       # on the head node
    ray start --address HEAD:6379          # on every worker node
    sbi-churn playtest --agent mcts-drl-myopic --checkpoint ckpt/ppo --levels 1-168 \\
        --runs 20 --backend ray --address HEAD:6379 --out runs_mcts.parquet

Results are saved as each task finishes, exactly as with the local backend, so the table is
the same for the same seeds, and an interrupted job resumes.
"""

from __future__ import annotations

from collections.abc import Callable

from sbi_churn.tables.errors import require

from .chunks import Chunk, play_chunk
from .players import AgentSpec

__all__ = ["run_ray"]


def run_ray(
    spec: AgentSpec,
    chunks: list[Chunk],
    on_done: Callable[[list[dict]], None],
    address: str | None = None,
    num_cpus: int | None = None,
) -> None:
    """Play ``chunks`` as Ray tasks (one CPU each) and hand each result to ``on_done``.

    Connects to ``address`` (``"auto"``, ``"HOST:PORT"`` or ``"ray://HOST:10001"``) unless Ray is
    already initialised; without an address a local Ray instance is started.
    """
    ray = require("ray", "ray", "the Ray playtesting backend")
    if not ray.is_initialized():
        ray.init(address=address, num_cpus=num_cpus, log_to_driver=False)
    task = ray.remote(num_cpus=1, max_retries=2)(play_chunk)
    pending = [task.remote(spec, c.level, c.runs) for c in chunks]
    try:
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            on_done(ray.get(ready[0]))
    finally:
        for ref in pending:  # on Ctrl-C: stop the rest; what is saved stays saved
            ray.cancel(ref, force=True)
