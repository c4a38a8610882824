"""Benchmark: the extended predictor's CMA-ES fit on the main job's data.

The README's main job (``sbi-churn forecast --agent ppo --feature-set F3``) fits
:class:`sbi_churn.predictors.extended.ExtendedPredictor` on the bundled benchmark's levels
1-134 and scores levels 135-168 against their held-back telemetry. This script builds the same
inputs as :mod:`sbi_churn.cli.forecast` and :func:`sbi_churn.studies.forecast.forecast_new_levels`
(F3 features of the bundled ``runs_ppo.parquet``, ``human.csv`` cut after level 134) and times,
in one process and one after the other:

* ``previous``: the implementation at git revision ``--previous`` (seeds one after another,
  the simulation gathering the players left at each level), loaded from git;
* ``n_jobs=1``: the current implementation in this process only (the simulation's speed-up
  alone);
* ``default``: the current implementation with its default ``n_jobs=-1`` (the seeds'
  strategies in lockstep, each round's candidates shared over one process per CPU).

For each it prints the fit's wall and CPU time (this process and its workers), each seed's
final loss and evaluations, and the held-back pass and churn MSE of the 5-seed average. The
seed-to-seed spread of the held-back MSE (each seed's parameters predicting alone) gives the
noise scale against which fits that should estimate the same thing are compared. The load
average is printed beside the timings: the machine is shared, so compare within one run.

Run: ``python benchmarks/bench_extended_fit.py [--previous REV|none] [--seeds 5]
[--evaluations 300] [--players 3000] [--out PATH]``; the output also goes to
``benchmarks/results/bench_extended_fit.txt``.
"""

from __future__ import annotations

import argparse
import copy
import importlib.util
import os
import subprocess
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from sbi_churn.features import compute_features
from sbi_churn.predictors.base import check_fit_inputs
from sbi_churn.predictors.extended import ExtendedPredictor
from sbi_churn.tables.io import read_human, read_runs
from sbi_churn.virtual_humans import BUNDLED_DIR

ROOT = Path(__file__).resolve().parents[1]
RESULT = ROOT / "benchmarks" / "results" / "bench_extended_fit.txt"
#: The last revision before the simulation kept its state per (player, copy) and the seeds
#: were fitted in worker processes.
PREVIOUS = "68c124b2b90fc1505f1342d5a6608e45cfcb22f0"
LAST_FIT_LEVEL = 134
RATES = ("pass_rate", "churn_rate")


def main_job_data(agent: str = "ppo", feature_set: str = "F3"):
    """Features of the whole sequence, Human rows to fit, Human rows held back (by level)."""
    runs = read_runs(BUNDLED_DIR / f"runs_{agent}.parquet")
    human = read_human(BUNDLED_DIR / "human.csv")
    features = compute_features(runs, agent, feature_set, n_levels=int(runs["level"].max()))
    _, by_level = check_fit_inputs(features, human)
    fit = by_level[by_level.index <= LAST_FIT_LEVEL].reset_index()
    return features, fit, by_level[by_level.index > LAST_FIT_LEVEL]


def previous_predictor_class(rev: str):
    """``ExtendedPredictor`` of git revision ``rev``, with that revision's simulation."""

    def show(path: str) -> str:
        return subprocess.run(
            ["git", "show", f"{rev}:{path}"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout

    folder = Path(tempfile.mkdtemp(prefix="bench_extended_"))
    names = {
        "sbi_churn.population._previous_paper_simulation": "population/paper_simulation.py",
        "sbi_churn.predictors._previous_extended": "predictors/extended.py",
    }
    modules = {}
    for name, path in names.items():
        path = f"sbi_churn/{path}"
        source = show(path).replace(
            "from ..population.paper_simulation import",
            "from sbi_churn.population._previous_paper_simulation import",
        )
        file = folder / Path(path).name
        file.write_text(source)
        spec = importlib.util.spec_from_file_location(name, file)
        modules[name] = importlib.util.module_from_spec(spec)
        sys.modules[name] = modules[name]
        spec.loader.exec_module(modules[name])
    return modules["sbi_churn.predictors._previous_extended"].ExtendedPredictor


def cpu_seconds() -> float:
    """User + system CPU seconds of this process and its finished children."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def load() -> str:
    return "load average " + " ".join(f"{x:.1f}" for x in os.getloadavg())


def held_back_mse(predicted, held) -> dict[str, float]:
    """Mean squared error per rate over the held-back levels, as forecast_new_levels scores."""
    return {r: float(np.mean((predicted.loc[held.index, r] - held[r]) ** 2)) for r in RATES}


def per_seed_mse(model, features, held) -> np.ndarray:
    """Held-back MSE ``(n_seeds, 2)`` of each seed's parameters predicting alone."""
    out = []
    for k, params in enumerate(model.population_params_):
        single = copy.copy(model)
        single.population_params_ = [params]
        single.random_state = model.random_state + k  # the cohort seed k has in the average
        mse = held_back_mse(single.predict(features), held)
        out.append([mse[r] for r in RATES])
    return np.array(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--previous", default=PREVIOUS, help="git revision, or 'none'")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--evaluations", type=int, default=300)
    parser.add_argument("--players", type=int, default=3000)
    parser.add_argument("--skip-sequential", action="store_true", help="no n_jobs=1 run")
    parser.add_argument("--out", type=Path, default=RESULT)
    args = parser.parse_args()
    lines: list[str] = []

    def say(text: str = "") -> None:
        print(text, flush=True)
        lines.append(text)

    features, fit_human, held = main_job_data()
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    say(f"bench_extended_fit, {datetime.now(UTC):%Y-%m-%d %H:%M} UTC")
    say(f"machine: {cpus} CPUs, shared with other jobs; numpy {np.__version__}")
    say(
        f"data: main job (ppo F3, bundled benchmark), fit on levels 1-{LAST_FIT_LEVEL} "
        f"({len(fit_human)} levels), held back {held.index.min()}-{held.index.max()} "
        f"({len(held)} levels)"
    )
    settings = dict(
        n_seeds=args.seeds, n_players_fit=args.players, max_evaluations=args.evaluations
    )
    say(f"settings: {settings} (the defaults: 5 seeds, 300 simulations, 3000 players)")
    runs = []
    if args.previous != "none":
        runs.append(
            (f"previous ({args.previous[:7]})", previous_predictor_class(args.previous)(**settings))
        )
    if not args.skip_sequential:
        runs.append(("n_jobs=1", ExtendedPredictor(**settings, n_jobs=1)))
    runs.append(("default (n_jobs=-1)", ExtendedPredictor(**settings)))

    results = {}
    for name, model in runs:
        say(f"{name}: start, {load()}")
        cpu, start = cpu_seconds(), time.perf_counter()
        model.fit(features, fit_human)
        wall, cpu = time.perf_counter() - start, cpu_seconds() - cpu
        start = time.perf_counter()
        mse = held_back_mse(model.predict(features), held)
        predict_s = time.perf_counter() - start
        history = model.fit_history_
        results[name] = (wall, [h["loss"] for h in history], mse)
        say(f"{name}: fit {wall:.1f} s wall, {cpu:.1f} s CPU, {load()}; predict {predict_s:.1f} s")
        say("  loss per seed:        " + " ".join(f"{h['loss']:.6f}" for h in history))
        say("  evaluations per seed: " + " ".join(f"{h['evaluations']}" for h in history))
        say(f"  held-back pass MSE {mse['pass_rate']:.6f}, churn MSE {mse['churn_rate']:.3e}")
    spread = per_seed_mse(model, features, held)
    say(
        "seed-to-seed noise (default run, each seed's parameters alone): held-back pass MSE "
        f"{spread[:, 0].mean():.6f} +- {spread[:, 0].std(ddof=1):.6f} (sd), churn MSE "
        f"{spread[:, 1].mean():.3e} +- {spread[:, 1].std(ddof=1):.3e} (sd); sd / sqrt(seeds) "
        f"{spread[:, 0].std(ddof=1) / np.sqrt(len(spread)):.6f} and "
        f"{spread[:, 1].std(ddof=1) / np.sqrt(len(spread)):.3e} scale a 5-seed average's noise"
    )
    names = list(results)
    reference = names[0]
    for name in names[1:]:
        wall, losses, mse = results[name]
        same = losses == results[reference][1] and mse == results[reference][2]
        say(
            f"{name} vs {reference}: {results[reference][0] / wall:.1f}x faster (wall); "
            f"losses and held-back MSE {'identical' if same else 'differ'}"
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
