"""Command-line settings shared by the Bayesian examples (small values make them quick)."""

from __future__ import annotations

import argparse


def sampler_arguments(description: str) -> argparse.ArgumentParser:
    """A parser with the NUTS and type-grid settings of ``BayesianPopulationPredictor``.

    The defaults are those of a real fit; ``--chains 1 --warmup 50 --draws 50 --grid-skill 6
    --grid-failures 10`` runs in about a minute (the examples' tests use such settings).
    """
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--chains", type=int, default=4, help="NUTS chains")
    parser.add_argument("--warmup", type=int, default=500, help="warm-up draws per chain")
    parser.add_argument("--draws", type=int, default=500, help="kept draws per chain")
    parser.add_argument("--grid-skill", type=int, default=16, help="skill quadrature nodes")
    parser.add_argument("--grid-failures", type=int, default=40, help="largest persistence")
    parser.add_argument("--seed", type=int, default=0)
    return parser


def predictor(args: argparse.Namespace):
    """The Bayesian population predictor with the parsed settings."""
    from sbi_churn.predictors.bayesian import BayesianPopulationPredictor

    return BayesianPopulationPredictor(
        num_chains=args.chains,
        num_warmup=args.warmup,
        num_samples=args.draws,
        n_skill=args.grid_skill,
        max_failures=args.grid_failures,
        seed=args.seed,
    )
