"""Command-line settings shared by the Bayesian examples (``--quick`` makes them fast)."""

from __future__ import annotations

import argparse

from sbi_churn.population.typegrid import DEFAULT_GRID

#: ``--quick``: 1 chain x (25 warm-up + 25 draws), trees of at most 2^4 - 1 leapfrog steps and a
#: 4-skill x 8-failure type grid. Enough to see what a script prints and writes, in seconds
#: once JAX has compiled the model; the diagnostics rightly call such a fit too short.
QUICK = {
    "chains": 1,
    "warmup": 25,
    "draws": 25,
    "max_tree_depth": 4,
    "grid_skill": 4,
    "grid_failures": 8,
}


def sampler_arguments(description: str) -> argparse.ArgumentParser:
    """A parser with the NUTS and type-grid settings of ``BayesianPopulationPredictor``.

    The defaults are those of a real fit (minutes); ``--quick`` replaces them by :data:`QUICK`.
    """
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--chains", type=int, default=4, help="NUTS chains")
    parser.add_argument("--warmup", type=int, default=500, help="warm-up draws per chain")
    parser.add_argument("--draws", type=int, default=500, help="kept draws per chain")
    parser.add_argument("--max-tree-depth", type=int, default=8, help="NUTS tree depth cap")
    parser.add_argument(
        "--grid-skill", type=int, default=DEFAULT_GRID.n_skill, help="skill quadrature nodes"
    )
    parser.add_argument(
        "--grid-failures", type=int, default=DEFAULT_GRID.max_failures, help="largest persistence"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--quick", action="store_true", help="a rough fit in seconds, to try the script"
    )
    return parser


def predictor(args: argparse.Namespace):
    """The Bayesian population predictor with the parsed settings (``--quick`` wins)."""
    from sbi_churn.population.typegrid import TypeGrid
    from sbi_churn.predictors.bayesian import BayesianPopulationPredictor
    from sbi_churn.predictors.settings import SamplerSettings

    settings = {**vars(args), **QUICK} if args.quick else vars(args)
    sampler = SamplerSettings(
        chains=settings["chains"],
        warmup=settings["warmup"],
        draws=settings["draws"],
        seed=args.seed,
        max_tree_depth=settings["max_tree_depth"],
    )
    grid = TypeGrid(settings["grid_skill"], settings["grid_failures"])
    return BayesianPopulationPredictor.from_settings(sampler, grid)


def fit_simulated_study(args: argparse.Namespace):
    """Simulate ``args.levels`` levels with ``args.runs`` PPO runs each and 5 000 players'
    telemetry (:func:`sbi_churn.worlds.synthetic.simulate_study`, seed ``args.seed``), compute
    the F3 features and fit :func:`predictor` on them: ``(features, fitted predictor)``."""
    from sbi_churn.features import compute_features
    from sbi_churn.worlds.synthetic import AgentSpec, simulate_study

    study = simulate_study(
        args.levels,
        agents={"ppo": AgentSpec(skill=0.5, runs=args.runs, budget_factor=4.0)},
        n_players=5000,
        seed=args.seed,
    )
    features = compute_features(study.runs, "ppo", "F3")
    return features, predictor(args).fit(features, study.human)
