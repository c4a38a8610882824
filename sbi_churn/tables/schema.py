"""Data contracts: the Runs, Human and Features tables, column by column.

:data:`RUNS`, :data:`HUMAN` and :data:`FEATURES` are :class:`Schema` objects: each table's
columns (type, bounds, whether required), key and cross-column rules. The validators that
enforce them are in :mod:`sbi_churn.tables.validation`; both are importable from
:mod:`sbi_churn.tables`.

Runs
    One row per AI play of one level. Key ``(level, agent, run)``.
Human
    One row per level with telemetry. Key ``level``.
Features
    One row per level, one float column per feature. Key ``level``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import pandas as pd

__all__ = [
    "FEATURES",
    "HUMAN",
    "RUNS",
    "Column",
    "Schema",
    "TableKind",
    "add_run_metrics",
    "detect_kind",
]

TableKind = Literal["runs", "human", "features"]
ValueKind = Literal["int", "float", "bool", "str"]


@dataclass(frozen=True)
class Column:
    """One column of a schema.

    ``low``/``high`` bound the values (inclusive); ``None`` means unbounded.
    """

    name: str
    kind: ValueKind
    low: float | None = None
    high: float | None = None
    required: bool = True
    doc: str = ""

    @property
    def kind_text(self) -> str:
        return {"int": "an integer", "float": "a number", "bool": "a boolean", "str": "text"}[
            self.kind
        ]

    def describe(self) -> str:
        text = self.kind_text
        if self.low is not None and self.high is not None:
            text += f" in [{fmt_number(self.low)}, {fmt_number(self.high)}]"
        elif self.low is not None:
            text += f" >= {fmt_number(self.low)}"
        return text


@dataclass(frozen=True)
class Schema:
    """A table's columns, key and cross-column rules.

    ``rules`` are ``(left, right)`` pairs meaning ``left <= right`` on every row.
    ``open_columns`` says whether columns beyond the schema are allowed.
    """

    kind: TableKind
    columns: tuple[Column, ...]
    key: tuple[str, ...]
    rules: tuple[tuple[str, str], ...] = ()
    open_columns: bool = False
    extra_kind: ValueKind | None = None
    doc: str = ""
    column_names: tuple[str, ...] = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "column_names", tuple(c.name for c in self.columns))


RUNS = Schema(
    kind="runs",
    columns=(
        Column("level", "int", low=1, doc="1-based position in the level sequence"),
        Column("agent", "str", doc="which AI player, e.g. 'ppo' or 'mcts-drl-myopic'"),
        Column("run", "int", low=0, doc="run number within (level, agent)"),
        Column("seed", "int", doc="the seed the run was played with"),
        Column("passed", "bool", doc="whether the level was passed within move_budget"),
        Column("moves_used", "int", low=0, doc="moves the agent used"),
        Column("move_budget", "int", low=1, doc="moves this agent was given"),
        Column("goals_required", "int", low=1, doc="total goal units of the level"),
        Column("goals_cleared", "int", low=0, doc="goal units done, capped per goal"),
    ),
    key=("level", "agent", "run"),
    rules=(("moves_used", "move_budget"), ("goals_cleared", "goals_required")),
    open_columns=True,
    doc="One row per AI play of one level.",
)

HUMAN = Schema(
    kind="human",
    columns=(
        Column("level", "int", low=1, doc="1-based position in the level sequence"),
        Column("pass_rate", "float", low=0, high=1, doc="mean over players of 1/attempts"),
        Column("churn_rate", "float", low=0, high=1, doc="share of players who then quit"),
        Column("players", "int", low=1, required=False, doc="how many players tried it"),
    ),
    key=("level",),
    doc="One row per level with telemetry.",
)

FEATURES = Schema(
    kind="features",
    columns=(Column("level", "int", low=1, doc="1-based position in the level sequence"),),
    key=("level",),
    open_columns=True,
    extra_kind="float",
    doc="One row per level, one float column per feature.",
)

SCHEMAS: dict[str, Schema] = {"runs": RUNS, "human": HUMAN, "features": FEATURES}


def detect_kind(columns: Sequence[str]) -> TableKind:
    """Guess a table's kind from its column names."""
    names = set(columns)
    if {"agent", "run"} <= names or {"moves_used", "move_budget"} & names:
        return "runs"
    if {"pass_rate", "churn_rate"} & names:
        return "human"
    return "features"


def add_run_metrics(runs: pd.DataFrame) -> pd.DataFrame:
    """Add the derived Runs columns of the design brief to a validated Runs table.

    ``moves_left = move_budget - moves_used`` if passed else 0,
    ``moves_left_ratio = moves_left / move_budget``,
    ``goals_cleared_pct = goals_cleared / goals_required``.
    """
    out = runs.copy()
    out["moves_left"] = np.where(out["passed"], out["move_budget"] - out["moves_used"], 0)
    out["moves_left_ratio"] = out["moves_left"] / out["move_budget"]
    out["goals_cleared_pct"] = out["goals_cleared"] / out["goals_required"]
    return out


def fmt_number(value: float) -> str:
    """``3`` for 3.0, ``0.25`` for 0.25: a bound or a value as an error message shows it."""
    value = float(value)
    return str(int(value)) if value.is_integer() else f"{value:g}"
