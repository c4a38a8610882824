"""Prior predictive check of the Bayesian population model on the forecasts' own covariates.

Does the model, before it sees any telemetry, expect rates a casual puzzle game has? For each
sequence below it draws ``--draws`` joint prior draws of the parameters and every level's
observed pass and churn rate (:func:`sbi_churn.population.prior_check.prior_predictive_check`,
through the predictor's ``prior_predictive``: the covariates a fit would see, standardised on
the released levels, with the position trend of ``sbi-churn forecast``), and reports the shares
inside the plausible ranges (pass 5-99 %, churn 0-30 % a level) and the quantiles:

* ``bundled``: the bundled benchmark's forecast (F3P of ``mcts-drl-myopic`` with PPO's best-run
  features, released levels 1-134 of 168);
* ``misspecified-<seed>``: the misspecified worlds of ``benchmarks/bench_worlds.py``.

Then, on the bundled sequence, which priors drive the implausible draws: the same check with
the persistence median held at ``--persistence`` failures, with every difficulty coefficient
and the intercept held at 0 (difficulty left to the level residuals), and with both.

    python benchmarks/studies/prior_predictive.py [--draws 400] [--world-seeds 0 1]
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import pandas as pd

RESULT = Path(__file__).resolve().parents[1] / "results" / "prior_predictive.txt"


def sequences(world_seeds: list[int]):
    """``(name, features, released human)`` of each sequence checked."""
    from sbi_churn.features import compute_features
    from sbi_churn.tables.io import read_human, read_runs
    from sbi_churn.virtual_humans import BUNDLED_DIR
    from sbi_churn.worlds.misspecified import WorldSettings, simulate_world

    runs = pd.concat(
        [read_runs(BUNDLED_DIR / f"runs_{agent}.parquet") for agent in ("mcts-drl-myopic", "ppo")]
    )
    human = read_human(BUNDLED_DIR / "human.csv")
    features = compute_features(runs, "mcts-drl-myopic", "F3P", human=human)
    yield "bundled", features, human[human["level"] <= 134]
    for seed in world_seeds:
        world = simulate_world(WorldSettings.draw(seed), seed)
        features = compute_features(world.runs, "mcts-drl-myopic", "F3P", human=world.human)
        released = world.human[world.human["level"] <= world.n_released]
        yield f"misspecified-{seed}", features, released


def what_drives_it(model, args, features, released, priors) -> list[str]:
    """The bundled sequence's check (``priors``: the one with every prior) with some priors
    replaced by fixed values."""
    import numpy as np

    from sbi_churn.predictors.design import ReleasedDesign

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the design names the features it leaves out
        design = ReleasedDesign().fit(features.set_index("level"), pd.Index(released["level"]))
    n_covariates = len(design.kept_names_) + 1  # the kept features and the level's position
    flat = {"difficulty_coef": np.zeros(n_covariates), "difficulty_intercept": 0.0}
    variants = {
        "the priors": None,
        f"persistence median {args.persistence:g}": {"persistence_median": args.persistence},
        "coefficients and intercept 0": flat,
        "both": {**flat, "persistence_median": args.persistence},
    }
    lines = ["== what drives it (bundled): some priors replaced by fixed values", ""]
    lines.append(f"{'held fixed':32s}  pass 5-99 % (pairs)  churn <= 30 % (games)  worst churn q50")
    for label, fixed in variants.items():
        if fixed is None:
            check = priors  # the main table's draws: the same seed, nothing held
        else:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                check = model.prior_predictive(
                    features, released, draws=args.draws, seed=args.seed, fixed=fixed
                )
        worst = check.quantiles().loc["highest churn_rate of a game", "q50"]
        lines.append(
            f"{label:32s}  {check.share_within()['pass_rate']:19.1%}  "
            f"{check.share_of_games_within()['churn_rate']:21.1%}  {worst:15.3f}"
        )
        print(lines[-1], flush=True)
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--draws", type=int, default=400)
    parser.add_argument("--world-seeds", type=int, nargs="*", default=[0, 1])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--persistence", type=float, default=44.0)
    args = parser.parse_args()

    from sbi_churn.predictors.bayesian import BayesianPopulationPredictor

    lines = [
        f"prior_predictive, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}",
        "command: python benchmarks/studies/prior_predictive.py " + " ".join(sys.argv[1:]),
        "",
    ]
    model = BayesianPopulationPredictor(position_trend=True)
    checked = {}
    for name, features, released in sequences(args.world_seeds):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the uninformative-feature notes of the fits
            check = model.prior_predictive(features, released, draws=args.draws, seed=args.seed)
        checked[name] = (features, released, check)
        lines += [f"== {name} ({len(features)} levels, {len(released)} released)", check.to_text()]
        lines.append("")
        print("\n".join(lines[-3:]), flush=True)
    lines += what_drives_it(model, args, *checked["bundled"])
    RESULT.write_text("\n".join(lines))
    print(f"wrote {RESULT}")


if __name__ == "__main__":
    main()
