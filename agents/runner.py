"""The playtesting runner: many runs of many levels, written as a Runs table that survives crashes.

Work is cut into *chunks*, a few runs of one level each. Every finished chunk is written at once
as a small CSV under ``<out>.parts/`` (written to a temporary name, then renamed, so a file is
either complete or absent). A Ctrl-C or crash therefore loses only the chunks in flight; a rerun
with the same arguments skips every ``(level, agent, run)`` already on disk and plays the rest.
When all chunks are done the parts are merged, deduplicated by key, validated against the Runs
contract and written to ``out`` (CSV or Parquet).

Each run's seed comes from ``(level, agent, run)`` alone (:func:`run_seed`), so a table does not
depend on the number of workers, on the backend, or on which runs were resumed.

Backends: ``"local"`` (a process pool on this machine, :func:`sbi_churn.parallel.run_tasks`;
1 worker plays in this process) and ``"ray"`` (one Ray task per chunk, on a local or remote
cluster; see :mod:`.ray_backend`).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np
import pandas as pd

from sbi_churn.parallel import run_tasks
from sbi_churn.tables import RUNS, validate_runs
from sbi_churn.tables.errors import SbiChurnError
from sbi_churn.tables.io import write_table

from .chunks import Chunk, play_chunk, run_seed
from .players import AgentSpec, check_levels

__all__ = ["Chunk", "RunStore", "parse_levels", "play_chunk", "playtest", "run_seed"]


def parse_levels(text: str) -> list[int]:
    """``"1-5,9,12-13"`` -> ``[1, 2, 3, 4, 5, 9, 12, 13]``."""
    levels: list[int] = []
    for part in str(text).split(","):
        part = part.strip()
        if not part:
            continue
        try:
            if "-" in part:
                low, high = (int(x) for x in part.split("-", 1))
                levels += list(range(low, high + 1))
            else:
                levels.append(int(part))
        except ValueError:
            raise SbiChurnError(
                f"levels {text!r}: {part!r} is not a level or a range like 1-168"
            ) from None
    if not levels or min(levels) < 1:
        raise SbiChurnError(f"levels {text!r}: give 1-based levels such as 1-168 or 3,7")
    return sorted(set(levels))


class RunStore:
    """The runs of one output file: finished chunks under ``<out>.parts/``, merged on read."""

    def __init__(self, out: str | Path) -> None:
        self.out = Path(out)
        self.parts = self.out.with_name(self.out.name + ".parts")

    def _frames(self) -> list[pd.DataFrame]:
        frames = []
        if self.out.is_file():
            from sbi_churn.tables.io import read_runs

            frames.append(read_runs(self.out))
        if self.parts.is_dir():
            frames += [pd.read_csv(p) for p in sorted(self.parts.glob("*.csv"))]
        return frames

    def table(self) -> pd.DataFrame | None:
        """All stored runs, one row per key (the first written wins), sorted by key."""
        frames = [f for f in self._frames() if len(f)]
        if not frames:
            return None
        df = pd.concat(frames, ignore_index=True)
        key = list(RUNS.key)
        df = df.drop_duplicates(key, keep="first").sort_values(key).reset_index(drop=True)
        contract = list(RUNS.column_names)
        df = df[contract + [c for c in df.columns if c not in contract]]
        return validate_runs(df, source=str(self.parts))

    def done(self, agent: str, settings: dict | None = None) -> set[tuple[int, int]]:
        """``(level, run)`` pairs of ``agent`` already stored.

        With ``settings`` (the columns that say how runs are made, ``AgentSpec.extras``: move
        budget, fidelities, search iterations), stored runs of ``agent`` made otherwise are an
        error: a resumed table must hold one way of playing per agent, or its features would
        silently mix them.
        """
        df = self.table()
        if df is None:
            return set()
        mine = df[df["agent"] == agent]
        if settings and len(mine):
            self._check_settings(mine, agent, settings)
        return set(zip(mine["level"].tolist(), mine["run"].tolist(), strict=True))

    def _check_settings(self, mine: pd.DataFrame, agent: str, settings: dict) -> None:
        for column, wanted in settings.items():
            if column not in mine:
                continue
            other = [v for v in mine[column].dropna().unique() if not _same_setting(v, wanted)]
            if other:
                raise SbiChurnError(
                    f"{self.out}: its {agent} runs were made with {column} "
                    f"{', '.join(sorted(_shown(v) for v in other))}, not {_shown(wanted)}; "
                    "write these runs to another file (--out) or delete the old ones"
                )

    def write_chunk(self, rows: list[dict]) -> None:
        """Save one finished chunk atomically (temporary file, fsync, rename)."""
        if not rows:
            return
        self.parts.mkdir(parents=True, exist_ok=True)
        first = rows[0]
        name = f"{first['agent']}_L{first['level']:04d}_r{rows[0]['run']:06d}-{rows[-1]['run']:06d}"
        tmp = self.parts / f".{name}.tmp"
        with tmp.open("w") as f:
            pd.DataFrame(rows).to_csv(f, index=False)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.parts / f"{name}.csv")

    def finalise(self) -> pd.DataFrame:
        """Merge the parts into ``out`` (validated) and return the table."""
        df = self.table()
        if df is None:
            raise SbiChurnError(f"{self.out}: no runs were played")
        write_table(df, self.out)
        return df


def _same_setting(stored, wanted) -> bool:
    """Equal as numbers where both are (a CSV column with gaps reads 64 back as 64.0)."""
    try:
        return float(stored) == float(wanted)
    except (TypeError, ValueError):
        return str(stored) == str(wanted)


def _shown(value) -> str:
    try:
        return f"{float(value):g}"
    except (TypeError, ValueError):
        return str(value)


def plan_chunks(
    levels: Iterable[int], runs: int, chunk_size: int, done: set[tuple[int, int]]
) -> list[Chunk]:
    """Chunks of at most ``chunk_size`` runs per level, for the runs not yet ``done``."""
    chunks = []
    for level in levels:
        todo = [r for r in range(runs) if (level, r) not in done]
        for i in range(0, len(todo), chunk_size):
            chunks.append(Chunk(int(level), tuple(todo[i : i + chunk_size])))
    return chunks


def run_local(
    spec: AgentSpec, chunks: list[Chunk], on_done: Callable[[list[dict]], None], workers: int
) -> None:
    """Play ``chunks`` in a pool of ``workers`` processes (1: in this process).

    On Ctrl-C or an error the chunks not yet started are dropped; every chunk handed to
    ``on_done`` is already saved.
    """
    run_tasks(play_chunk, [(spec, c.level, c.runs) for c in chunks], workers, on_done)


def playtest(
    spec: AgentSpec,
    levels: Iterable[int],
    runs: int,
    out: str | Path,
    workers: int = 1,
    backend: str = "local",
    address: str | None = None,
    chunk_size: int | None = None,
    progress: bool = True,
) -> pd.DataFrame:
    """Play ``runs`` runs of every level with ``spec``; write and return the Runs table.

    Resumable: runs already under ``out``'s parts are skipped; runs of the same agent stored
    with other settings (move budget, fidelities, iterations) are an error, not a mix.
    ``chunk_size`` defaults to 5 runs for MCTS (slow runs: save often) and 50 otherwise.
    """
    levels = list(levels)
    check_levels(spec, levels)
    store = RunStore(out)
    done = store.done(spec.name, spec.extras())
    if chunk_size is None:
        chunk_size = 5 if spec.agent.mcts is not None else 50
    chunks = plan_chunks(levels, runs, chunk_size, done)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=sum(len(c.runs) for c in chunks), unit="run", desc=f"{spec.name}")

    def on_done(rows: list[dict]) -> None:
        store.write_chunk(rows)
        if bar is not None:
            bar.update(len(rows))
            bar.set_postfix(pass_rate=f"{np.mean([r['passed'] for r in rows]):.2f}")

    try:
        if backend == "local":
            run_local(spec, chunks, on_done, workers)
        elif backend == "ray":
            from .ray_backend import run_ray

            run_ray(spec, chunks, on_done, address=address)
        else:
            raise SbiChurnError(f"unknown backend {backend!r}; choose local or ray")
    finally:
        if bar is not None:
            bar.close()
    table = store.finalise()
    wanted = {(level, r) for level in levels for r in range(runs)}
    mine = table[(table["agent"] == spec.name)]
    return mine[[(lv, r) in wanted for lv, r in zip(mine["level"], mine["run"], strict=True)]]
