"""Per-level features from AI runs: the paper's F16, F3 and F3P, and F20 (paper Sections 4.2, 5.2).

A Runs table holds one row per AI play of one level. For one agent, every level of the sequence
becomes one Features row. With the derived run metrics of :func:`sbi_churn.tables.add_run_metrics`
(``moves_left_ratio`` is 0 for a failed run, ``goals_cleared_pct`` is in [0, 1]):

F16
    ``pass_mean``, ``pass_std`` and, for ``goals_cleared_pct`` and ``moves_left_ratio`` each,
    mean, std and the 5th, 10th, 25th, 50th and 75th percentiles (2 + 7 + 7 = 16 columns),
    over all runs of the level.
F20
    F16 plus ``*_min`` and ``*_max`` of the two metrics (the paper's prose names them; its count
    of 16 does not).
F3
    ``pass_mean``, ``goals_cleared_pct_mean``, ``moves_left_ratio_mean`` over all runs.
F3P
    ``pass_mean`` over all runs, ``moves_left_ratio_best15_mean`` over the best 15 % of runs and
    ``goals_cleared_pct_best5_mean`` over the best 5 % (both fractions are parameters; the column
    names carry them). "Best" ranks runs by passed, then moves left, then goals cleared.
    For an MCTS agent (few runs) the paper combines F3 of the MCTS runs with the two best-run
    features of the DRL runs: five columns, the best-run ones taken from ``best_run_agent``.

Conventions: standard deviations are population ones (``ddof = 0``, defined for a single run);
percentiles use linear interpolation between order statistics (numpy's default). The best
``k = ceil(fraction * n_runs)`` runs are used (at least one); ties after the three ranking keys
are broken by run number.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from ..tables import add_run_metrics, validate_features, validate_human, validate_runs
from ..tables.errors import TableError

__all__ = [
    "DEFAULT_GOALS_BEST_FRACTION",
    "DEFAULT_MOVES_LEFT_BEST_FRACTION",
    "FEATURE_SETS",
    "PERCENTILES",
    "agent_runs",
    "best_run_column",
    "best_run_mean",
    "check_run_levels",
    "compute_feature_tables",
    "compute_features",
    "n_best_runs",
    "rank_best_runs",
]

FEATURE_SETS: tuple[str, ...] = ("F16", "F20", "F3", "F3P")
#: The paper's best-run fractions (Section 5.2, from its Figure 2).
DEFAULT_MOVES_LEFT_BEST_FRACTION = 0.15
DEFAULT_GOALS_BEST_FRACTION = 0.05
#: Percentiles of the F16 distribution statistics.
PERCENTILES: tuple[int, ...] = (5, 10, 25, 50, 75)
_METRICS = ("goals_cleared_pct", "moves_left_ratio")


def best_run_column(metric: str, fraction: float) -> str:
    """Column name of a best-run mean, e.g. ``moves_left_ratio_best15_mean`` for 0.15.

    A fraction that is not a whole percentage is written with ``p`` for the point:
    0.125 -> ``best12p5``.
    """
    pct = round(100 * fraction, 6)
    text = str(int(pct)) if float(pct).is_integer() else f"{pct:g}".replace(".", "p")
    return f"{metric}_best{text}_mean"


def rank_best_runs(runs: pd.DataFrame) -> pd.DataFrame:
    """Order runs best first within each level: passed, then moves left, then goals cleared.

    ``runs`` must carry the derived metrics (:func:`~sbi_churn.tables.add_run_metrics`). Moves
    left and goals cleared are compared as ``moves_left_ratio`` and ``goals_cleared_pct``, which
    order runs of one level and agent exactly as the raw counts do when the budget and goals are
    fixed, and stay meaningful when they are not. Ties are broken by run number.
    """
    return runs.sort_values(
        ["level", "passed", "moves_left_ratio", "goals_cleared_pct", "run"],
        ascending=[True, False, False, False, True],
        kind="mergesort",
    )


def n_best_runs(n_runs: np.ndarray, fraction: float) -> np.ndarray:
    """How many best runs a fraction keeps: ``max(1, ceil(fraction * n_runs))``, elementwise."""
    # round() first: 0.15 * 20 is 3.0000000000000004 in floating point, and ceil would give 4.
    return np.maximum(1, np.ceil(np.round(fraction * n_runs, 9))).astype(int)


def best_run_mean(runs: pd.DataFrame, metric: str, fraction: float) -> pd.Series:
    """Mean of ``metric`` over the best ``ceil(fraction * n)`` runs of each level.

    Returns a Series indexed by level. ``runs`` carries the derived metrics and one agent.
    """
    _check_fraction(fraction, metric)
    ranked = rank_best_runs(runs)
    position = ranked.groupby("level").cumcount().to_numpy()
    n_runs = ranked.groupby("level")["run"].transform("size").to_numpy()
    keep = position < n_best_runs(n_runs, fraction)
    return ranked.loc[keep].groupby("level")[metric].mean()


def _check_fraction(fraction: float, name: str) -> None:
    if not (0 < fraction <= 1):
        raise TableError(
            f"best-run fraction {fraction!r} for {name} is outside (0, 1]",
            source="features",
            expected="a fraction such as 0.15 for the best 15 % of runs",
        )


def _distribution_stats(groups, metric: str, with_extremes: bool) -> dict[str, pd.Series]:
    values = groups[metric]
    out = {
        f"{metric}_mean": values.mean(),
        f"{metric}_std": values.std(ddof=0),
    }
    if with_extremes:
        out[f"{metric}_min"] = values.min()
        out[f"{metric}_max"] = values.max()
    for q in PERCENTILES:
        out[f"{metric}_p{q:02d}"] = values.quantile(q / 100, interpolation="linear")
    return out


def agent_runs(runs: pd.DataFrame, agent: str) -> pd.DataFrame:
    """The rows of one agent; a clear error naming the agents present when it has none."""
    chosen = runs[runs["agent"] == agent]
    if chosen.empty:
        agents = ", ".join(sorted(runs["agent"].unique()))
        raise TableError(
            f"no runs of agent {agent!r}",
            source=runs.attrs.get("source", "runs"),
            column="agent",
            expected=f"one of the agents in the table ({agents})",
        )
    return chosen


def check_run_levels(
    levels: np.ndarray, agent: str, n_levels: int | None, human: pd.DataFrame | None
) -> int:
    """Check that ``agent``'s runs cover the sequence 1..L; return L."""
    last = int(levels.max())
    if n_levels is not None:
        if last > n_levels:
            raise TableError(
                f"agent {agent!r} has runs of level {last}, beyond the sequence of "
                f"{n_levels} levels",
                source="runs",
                level=last,
                column="level",
                expected=f"levels in 1..{n_levels}",
            )
        last = n_levels
    if human is not None:
        beyond = human["level"].to_numpy()
        beyond = beyond[beyond > last]
        if beyond.size:
            raise TableError(
                f"level {int(beyond[0])} has telemetry but agent {agent!r} has no runs of it "
                f"(its runs end at level {last})",
                source="human",
                level=int(beyond[0]),
                column="level",
                expected=f"Human levels within the sequence 1..{last}",
            )
    missing = np.setdiff1d(np.arange(1, last + 1), levels)
    if missing.size:
        problem = f"agent {agent!r} has no runs of level {int(missing[0])}"
        if human is not None and np.isin(missing, human["level"].to_numpy()).any():
            first = int(missing[np.isin(missing, human["level"].to_numpy())][0])
            problem = f"agent {agent!r} has no runs of level {first}, which has telemetry"
        raise TableError(
            problem + f" ({missing.size} level{'s' if missing.size > 1 else ''} missing)",
            source="runs",
            level=int(missing[0]),
            column="level",
            expected=f"runs of every level 1..{last} of the sequence",
        )
    return last


def compute_features(
    runs: pd.DataFrame,
    agent: str,
    feature_set: str = "F3P",
    *,
    moves_left_best_fraction: float = DEFAULT_MOVES_LEFT_BEST_FRACTION,
    goals_best_fraction: float = DEFAULT_GOALS_BEST_FRACTION,
    best_run_agent: str | None = "auto",
    n_levels: int | None = None,
    human: pd.DataFrame | None = None,
) -> pd.DataFrame:
    """Features of one agent's runs, one row per level of the sequence 1..L.

    Parameters
    ----------
    runs:
        A Runs table (validated here).
    agent:
        Whose runs, e.g. ``"ppo"`` or ``"mcts-drl-myopic"``.
    feature_set:
        ``"F16"``, ``"F20"``, ``"F3"`` or ``"F3P"`` (see the module docstring).
    moves_left_best_fraction, goals_best_fraction:
        Best-run fractions of F3P's ``moves_left_ratio`` and ``goals_cleared_pct`` means.
    best_run_agent:
        Whose runs give F3P's two best-run features. ``"auto"``: ``"ppo"`` for an agent whose
        name starts with ``mcts`` (the paper's MCTS + DRL combination, which then also keeps
        F3's two all-run means of the MCTS runs), the agent itself otherwise. ``None``: the
        agent itself.
    n_levels:
        Length of the sequence; by default the agent's highest level.
    human:
        The Human table, if any: every level with telemetry must have runs.

    Returns
    -------
    A validated Features table: ``level`` plus one float column per feature.

    Raises
    ------
    TableError
        When a level of the sequence (or one with telemetry) has no runs of the agent.
    """
    if feature_set not in FEATURE_SETS:
        raise TableError(
            f"unknown feature set {feature_set!r}",
            source="features",
            expected="one of " + ", ".join(FEATURE_SETS),
        )
    runs = add_run_metrics(validate_runs(runs, source="runs"))
    if human is not None:
        human = validate_human(human, source="human")
    own = agent_runs(runs, agent)
    last = check_run_levels(own["level"].unique(), agent, n_levels, human)
    own = own.assign(pass_value=own["passed"].astype(float))
    groups = own.groupby("level")
    columns: dict[str, pd.Series] = {"pass_mean": groups["pass_value"].mean()}

    if feature_set in ("F16", "F20"):
        columns["pass_std"] = groups["pass_value"].std(ddof=0)
        for metric in _METRICS:
            columns.update(_distribution_stats(groups, metric, feature_set == "F20"))
    elif feature_set == "F3":
        for metric in _METRICS:
            columns[f"{metric}_mean"] = groups[metric].mean()
    else:
        _check_fraction(moves_left_best_fraction, "moves_left_ratio")
        _check_fraction(goals_best_fraction, "goals_cleared_pct")
        source_agent = agent
        if best_run_agent == "auto":
            source_agent = "ppo" if agent.lower().startswith("mcts") else agent
        elif best_run_agent is not None:
            source_agent = best_run_agent
        if source_agent != agent:
            # Paper Section 5.2: 20 MCTS runs are too few for best-run means, so F3 of the
            # MCTS runs is combined with the best-run features of the DRL runs.
            for metric in _METRICS:
                columns[f"{metric}_mean"] = groups[metric].mean()
            best = agent_runs(runs, source_agent)
            best = best[best["level"] <= last]
            check_run_levels(best["level"].unique(), source_agent, last, human)
        else:
            best = own
        columns[best_run_column("moves_left_ratio", moves_left_best_fraction)] = best_run_mean(
            best, "moves_left_ratio", moves_left_best_fraction
        )
        columns[best_run_column("goals_cleared_pct", goals_best_fraction)] = best_run_mean(
            best, "goals_cleared_pct", goals_best_fraction
        )

    table = pd.DataFrame(columns)
    table.index.name = "level"
    table = table.reset_index()
    return validate_features(table, source=f"features({agent}, {feature_set})")


def compute_feature_tables(
    runs: pd.DataFrame,
    agents: Sequence[str] | None = None,
    feature_sets: Sequence[str] = ("F16", "F3", "F3P"),
    **kwargs,
) -> dict[tuple[str, str], pd.DataFrame]:
    """:func:`compute_features` for every (agent, feature set); keys ``(agent, feature_set)``.

    ``agents`` defaults to every agent in the Runs table; ``kwargs`` go to
    :func:`compute_features`.
    """
    if agents is None:
        agents = sorted(validate_runs(runs, source="runs")["agent"].unique())
    return {
        (agent, fs): compute_features(runs, agent, fs, **kwargs)
        for agent in agents
        for fs in feature_sets
    }
