"""Benchmark: the extended predictor's CMA-ES fit on a simulated 168-level study.

Prints the fit time of :class:`sbi_churn.predictors.extended.ExtendedPredictor` with the
paper's protocol (5 optimiser seeds; our defaults of 300 simulations per seed and 3 000
simulated players while fitting), beside, measured in the same process: the baseline
predictor's fit (the ratio's reference), one population simulation of the fit cohort and one
of the paper's 95 266 players, and the fitted parameters against the truth.

Run: ``python benchmarks/bench_extended_fit.py [--seeds 5] [--evaluations 300]
[--players 3000] [--levels 168]``. Single-threaded (numpy); timings on a shared machine vary
with its load, so compare ratios within one run; the fit's CPU time is printed too.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sbi_churn.features import compute_features
from sbi_churn.population.paper_simulation import PopulationSimulator, simulate_population
from sbi_churn.predictors.baseline import BaselinePredictor
from sbi_churn.predictors.extended import ExtendedPredictor
from sbi_churn.synthetic import simulate_study


def timed(fn, repeat: int = 1) -> tuple[float, object]:
    best, out = np.inf, None
    for _ in range(repeat):
        start = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - start)
    return best, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--levels", type=int, default=168)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--evaluations", type=int, default=300)
    parser.add_argument("--players", type=int, default=3000)
    parser.add_argument("--human-players", type=int, default=95_266)
    args = parser.parse_args()

    study = simulate_study(args.levels, n_players=args.human_players, seed=0)
    features = compute_features(study.runs, "ppo", "F3P")
    print(
        f"simulated study: {args.levels} levels, {len(study.runs)} runs, "
        f"{args.human_players} players; features ppo F3P"
    )

    t_base, _ = timed(lambda: BaselinePredictor().fit(features, study.human), repeat=5)
    sim = PopulationSimulator(args.levels, args.players, seed=0)
    sim.run(study.difficulty, study.population)  # fill the noise cache, as a fit does
    t_sim, _ = timed(lambda: sim.run(study.difficulty, study.population), repeat=3)
    t_big, _ = timed(
        lambda: simulate_population(study.difficulty, study.population, 95_266, seed=1)
    )
    model = ExtendedPredictor(
        n_seeds=args.seeds, n_players_fit=args.players, max_evaluations=args.evaluations
    )
    cpu_start = time.process_time()
    t_fit, _ = timed(lambda: model.fit(features, study.human))
    cpu_fit = time.process_time() - cpu_start
    t_pred, predicted = timed(lambda: model.predict(features))
    evaluations = sum(h["evaluations"] for h in model.fit_history_)

    print(f"baseline fit (reference):               {t_base * 1e3:9.2f} ms")
    print(f"one simulation, {args.players} players (cached): {t_sim * 1e3:9.1f} ms")
    print(f"one simulation, 95 266 players x {args.levels}:    {t_big:9.2f} s")
    print(
        f"extended fit, {args.seeds} seeds x <= {args.evaluations} evals: {t_fit:9.1f} s "
        f"({evaluations} simulations, {t_fit / evaluations * 1e3:.1f} ms each; "
        f"{t_fit / t_base:.0f} x the baseline fit)"
    )
    print(f"extended fit CPU time (load-independent):  {cpu_fit:9.1f} s")
    print(f"extended predict ({args.seeds} x 20 000 players): {t_pred:9.2f} s")
    table = model.population_table()
    fitted = table.drop(columns=["seed", "loss", "evaluations"]).median()
    print("population parameters (median over seeds) vs truth:")
    for name, value in study.population.as_dict().items():
        print(f"  {name:22s} {fitted[name]:10.4f}   truth {value:10.4f}")
    human = study.human.set_index("level")
    for rate in ("pass_rate", "churn_rate"):
        mse = np.mean((predicted.loc[human.index, rate] - human[rate]) ** 2)
        print(f"in-sample {rate} MSE: {mse:.6f}")


if __name__ == "__main__":
    main()
