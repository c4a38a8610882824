"""The paper's Sections 5-6 on a benchmark folder: Table 1, Figures 2-5, Table 2, findings.

:func:`reproduce` reads a benchmark folder (by default the bundled virtual-human benchmark)::

    human.csv                     the Human table
    runs_ppo.parquet              Runs of the DRL agent (paper: "DRL"), agent ``ppo``
    runs_mcts-drl-myopic.parquet  Runs of DRL-Myopic MCTS (paper: "MCTS")
    runs_mcts-hardest.parquet     optional: the four MCTS variants and PPO on the five hardest
                                  levels (the Runs of ``sbi-churn table2``), for Table 2

and runs the paper's grid with :func:`sbi_churn.studies.evaluation.evaluate`: the 12 configurations
``{Baseline, Extended} x {DRL, MCTS} x {F16, F3, F3P}`` in the paper's Table 1 order, plus the
Bayesian population model with each feature set (of ``bayesian_agent``), 5-fold CV over the
levels with telemetry. Every (configuration, fold) fit is cached under ``OUT/cache`` keyed by the
data's fingerprint and every setting, so a rerun skips finished fits. The findings the paper
draws from its tables are then checked on ours
(:func:`sbi_churn.studies.paper_findings.findings`). :mod:`sbi_churn.reports.reproduction`
writes the files and the report.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from ..population.typegrid import DEFAULT_GRID, TypeGrid
from ..predictors.settings import SamplerSettings
from ..tables.errors import SbiChurnError
from .paper_findings import FEATURE_SETS, PAPER_AGENTS, POINT_PREDICTORS, Finding, findings

__all__ = [
    "HARDEST_FILE",
    "BenchmarkTables",
    "ReproductionResult",
    "ReproductionSettings",
    "make_predictors",
    "read_benchmark",
    "reproduce",
    "reproduction_configs",
]

HARDEST_FILE = "runs_mcts-hardest.parquet"

#: Benchmark file -> (what it is, the command that makes it).
_REQUIRED = {
    "human.csv": ("the Human table", "sbi-churn benchmark cohort --out FOLDER"),
    "runs_ppo.parquet": (
        "the PPO Runs table",
        "sbi-churn playtest --agent ppo --runs 200 --out FOLDER/runs_ppo.parquet",
    ),
    "runs_mcts-drl-myopic.parquet": (
        "the DRL-Myopic MCTS Runs table",
        "sbi-churn playtest --agent mcts-drl-myopic --runs 5 "
        "--out FOLDER/runs_mcts-drl-myopic.parquet",
    ),
}
HARDEST_COMMAND = (
    f"sbi-churn table2 --human FOLDER/human.csv --out DIR, then copy DIR/{HARDEST_FILE} into FOLDER"
)


@dataclass(frozen=True)
class ReproductionSettings:
    """Every setting that changes a number (all of them key the fit cache); a Bayesian agent
    or feature set that does not exist is refused here, before any table is read.

    ``seed`` seeds the CV folds, the extended predictor's optimiser and NUTS (it replaces
    ``sampler``'s seed); ``sampler`` and ``grid`` are the Bayesian fits' NUTS settings and
    type grid. The extended predictor averages ``extended_seeds`` optimiser seeds per fold, as
    the paper did with 5.
    """

    folds: int = 5
    seed: int = 0
    skip_bayesian: bool = False
    bayesian_agent: str = "mcts-drl-myopic"
    bayesian_feature_sets: tuple[str, ...] = FEATURE_SETS
    sampler: SamplerSettings = field(default_factory=lambda: SamplerSettings(warmup=500, draws=500))
    grid: TypeGrid = DEFAULT_GRID
    extended_seeds: int = 5
    extended_players: int = 3000
    extended_evaluations: int = 300

    def __post_init__(self) -> None:
        if self.skip_bayesian:
            return
        if self.bayesian_agent not in PAPER_AGENTS:
            raise SbiChurnError(
                f"unknown Bayesian agent {self.bayesian_agent!r}; choose ppo or mcts-drl-myopic"
            )
        unknown = [fs for fs in self.bayesian_feature_sets if fs not in FEATURE_SETS]
        if unknown or not self.bayesian_feature_sets:
            raise SbiChurnError(
                f"Bayesian feature sets {list(self.bayesian_feature_sets)}: choose one or "
                f"more of {', '.join(FEATURE_SETS)}"
            )


@dataclass
class BenchmarkTables:
    """The validated tables of a benchmark folder; ``hardest`` is None when absent."""

    folder: Path
    human: pd.DataFrame
    runs: pd.DataFrame
    hardest: pd.DataFrame | None


@dataclass
class ReproductionResult:
    """What :func:`reproduce` computed; :func:`sbi_churn.reports.reproduction.write_outputs`
    writes it."""

    tables: BenchmarkTables
    settings: ReproductionSettings
    table1: pd.DataFrame
    folds: pd.DataFrame
    predictions: pd.DataFrame
    correlation: pd.DataFrame
    table2: pd.DataFrame | None
    table2_markdown: str | None
    findings: list[Finding]
    fits_run: int = 0
    fits_reused: int = 0
    notes: list[str] = field(default_factory=list)


# ------------------------------------------------------------------------------------------
# Inputs


def _find(folder: Path, name: str) -> Path | None:
    """``name`` in ``folder``, or the same table as CSV (``runs_ppo.csv``)."""
    for path in (folder / name, (folder / name).with_suffix(".csv")):
        if path.is_file():
            return path
    return None


def read_benchmark(folder: str | Path) -> BenchmarkTables:
    """Read and validate the benchmark folder's tables.

    Raises
    ------
    SbiChurnError
        One line naming the first missing table and the command that makes it.
    """
    from ..tables.io import read_human, read_runs

    folder = Path(folder)
    if not folder.is_dir():
        raise SbiChurnError(f"{folder}: no such benchmark folder")
    paths = {}
    for name, (what, command) in _REQUIRED.items():
        paths[name] = _find(folder, name)
        if paths[name] is None:
            raise SbiChurnError(
                f"{folder} has no {name} ({what}); make it with: "
                + command.replace("FOLDER", str(folder))
            )
    human = read_human(paths["human.csv"])
    runs = pd.concat(
        [read_runs(paths[n]) for n in ("runs_ppo.parquet", "runs_mcts-drl-myopic.parquet")],
        ignore_index=True,
    )
    hardest_path = _find(folder, HARDEST_FILE)
    hardest = read_runs(hardest_path) if hardest_path is not None else None
    return BenchmarkTables(folder=folder, human=human, runs=runs, hardest=hardest)


def reproduction_configs(settings: ReproductionSettings) -> list[tuple[str, str, str]]:
    """``(agent, feature_set, predictor)`` in the paper's Table 1 order, then the Bayesian."""
    configs = [
        (agent, fs, predictor)
        for predictor in POINT_PREDICTORS
        for agent in PAPER_AGENTS
        for fs in FEATURE_SETS
    ]
    if not settings.skip_bayesian:
        configs += [
            (settings.bayesian_agent, fs, "bayesian")
            for fs in FEATURE_SETS
            if fs in settings.bayesian_feature_sets
        ]
    return configs


def make_predictors(settings: ReproductionSettings) -> dict:
    """Unfitted predictors by name, from the settings."""
    from ..predictors.baseline import BaselinePredictor
    from ..predictors.extended import ExtendedPredictor

    out = {
        "baseline": BaselinePredictor(),
        "extended": ExtendedPredictor(
            n_seeds=settings.extended_seeds,
            random_state=settings.seed,
            n_players_fit=settings.extended_players,
            max_evaluations=settings.extended_evaluations,
        ),
    }
    if not settings.skip_bayesian:
        try:
            from ..predictors.bayesian import BayesianPopulationPredictor
        except ImportError as exc:
            raise SbiChurnError(
                f"the Bayesian predictor is not available ({exc}); pass --skip-bayesian"
            ) from exc
        out["bayesian"] = BayesianPopulationPredictor.from_settings(
            settings.sampler.replace(seed=settings.seed), settings.grid
        )
    return out


# ------------------------------------------------------------------------------------------
# The run


def reproduce(
    folder: str | Path,
    out: str | Path,
    settings: ReproductionSettings | None = None,
    *,
    predictors: Mapping | None = None,
    progress: bool = True,
) -> ReproductionResult:
    """Compute Table 1, Figure 2's curves, Table 2 and the findings; resumable.

    ``predictors`` (name -> predictor or factory) replaces :func:`make_predictors`' (for tests
    and for your own predictors under the same names). Fits are cached under ``out/cache``.
    """
    from ..features import compute_feature_tables
    from ..features.correlation import best_run_correlation
    from .evaluation import evaluate

    settings = settings or ReproductionSettings()
    tables = read_benchmark(folder)
    configs = reproduction_configs(settings)
    predictors = dict(predictors) if predictors is not None else make_predictors(settings)
    features = compute_feature_tables(
        tables.runs, list(PAPER_AGENTS), FEATURE_SETS, human=tables.human
    )
    cache = Path(out) / "cache"
    before = _n_cached(cache)
    result = evaluate(
        features,
        tables.human,
        predictors,
        configs,
        split="cv",
        n_splits=settings.folds,
        seed=settings.seed,
        cache_dir=cache,
        progress=progress,
    )
    fits_run = _n_cached(cache) - before
    folds = _paper_names(result.folds)
    table1 = result.table1()
    table1 = _paper_names(table1)
    predictions = _paper_names(result.predictions)
    correlation = best_run_correlation(tables.runs, tables.human, agent="ppo")
    notes: list[str] = []
    table2, table2_md = _table2(tables, notes)
    return ReproductionResult(
        tables=tables,
        settings=settings,
        table1=table1,
        folds=folds,
        predictions=predictions,
        correlation=correlation,
        table2=table2,
        table2_markdown=table2_md,
        findings=findings(folds, table2),
        fits_run=fits_run,
        fits_reused=len(folds) - fits_run,
        notes=notes,
    )


def _n_cached(cache: Path) -> int:
    return sum(1 for _ in cache.glob("*/*.json")) if cache.is_dir() else 0


def _paper_names(table: pd.DataFrame) -> pd.DataFrame:
    """Agent ids as the paper names them (DRL, MCTS), the id kept in ``agent_id``."""
    table = table.copy()
    table.insert(table.columns.get_loc("agent") + 1, "agent_id", table["agent"])
    table["agent"] = table["agent"].map(lambda a: PAPER_AGENTS.get(a, a))
    return table


def _table2(tables: BenchmarkTables, notes: list[str]):
    """Table 2's summary and Markdown from the hardest-levels runs (PPO from runs_ppo if absent)."""
    if tables.hardest is None:
        notes.append(
            f"Table 2 is missing: {tables.folder} has no {HARDEST_FILE}; make it with: "
            + HARDEST_COMMAND.replace("FOLDER", str(tables.folder))
        )
        return None, None
    from .table2 import hardest_levels, summarise, to_markdown

    runs = tables.hardest
    levels = sorted(int(x) for x in runs["level"].unique())
    if "ppo" not in set(runs["agent"]):
        ppo = tables.runs[(tables.runs["agent"] == "ppo") & tables.runs["level"].isin(levels)]
        runs = pd.concat([runs, ppo], ignore_index=True)
        notes.append(f"Table 2's PPO row is taken from runs_ppo on levels {levels}.")
    expected = hardest_levels(tables.human)
    if levels != expected:
        notes.append(
            f"Table 2's runs are of levels {levels}; the five hardest by human pass rate are "
            f"{expected}."
        )
    summary = summarise(runs)
    return summary, to_markdown(summary)
