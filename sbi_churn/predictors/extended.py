"""The paper's extended predictor: baseline difficulty driving a simulated player population.

Roohi et al. (2020), as summarised in Section 3.3 of the 2021 paper:

1. the baseline linear regression predicts each level's pass rate ``p_hat_l`` from features;
2. normalised over the levels of the fit sequence, it becomes a difficulty
   ``d_l = -(p_hat_l - mean(p_hat)) / sd(p_hat)`` (high where the predicted pass rate is low);
   the mean and sd are kept, so a level's difficulty does not depend on which other levels
   are predicted with it;
3. the player-population simulation of :mod:`sbi_churn.population.paper_simulation` turns the
   difficulties into pass and churn rates for every level;
4. its population parameters are fitted by CMA-ES (the ``cma`` package), minimising

       L(theta) = mean_l (pass_l - pass_hat_l)^2 / var(pass) + w * mean_l (churn_l - churn_hat_l)^2
                  / var(churn)

   over the levels with telemetry (each term scaled by the variance of the human rates so
   that churn, a hundred times smaller, counts), while the simulation runs the whole sequence
   (who reaches a level depends on every level before it);
5. the fit is repeated for ``n_seeds`` optimiser seeds (each with its own simulated cohort,
   whose dice are common to all candidates of that run), and predictions average the
   simulations of the ``n_seeds`` fitted parameter vectors (each with a fresh cohort of
   ``n_players_predict``). Besides ``pass_rate`` and ``churn_rate``, :meth:`predict` returns
   ``reached_share`` (the share of the cohort that tried the level, the retention curve) and
   the Monte-Carlo standard errors ``pass_rate_mc_se`` and ``churn_rate_mc_se`` of the
   averages.
"""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd

from ..population.paper_simulation import PopulationParams, PopulationSimulator
from .base import RatePredictor
from .baseline import BaselinePredictor
from .extended_cma import PopulationLoss, fit_seeds, n_workers

__all__ = ["SEARCH_BOUNDS", "ExtendedPredictor"]

#: Box in CMA-ES coordinates (:meth:`PopulationParams.to_vector`), keeping the search in
#: behaviourally sensible ranges: skill mean in [-3, 3] noise sds, skill sd and difficulty scale
#: in [0.05, 5], learning in [0.001, 1] per failure, persistence in [0.5, 100] failures,
#: boredom in [1e-4, 0.5].
SEARCH_BOUNDS = (
    np.array(
        [-3, np.log(0.05), np.log(0.05), np.log(1e-3), np.log(0.5), np.log(1e-4 / (1 - 1e-4))]
    ),
    np.array([3, np.log(5.0), np.log(5.0), np.log(1.0), np.log(100.0), 0.0]),
)

#: Player-levels a fit must simulate (seeds x evaluations x players x levels) before an
#: automatic ``n_jobs`` starts worker processes: about 8 s of simulation here, against about a
#: second to start a worker (the main job's fit simulates 7.6e8).
_WORTH_A_WORKER = 10**8


class ExtendedPredictor(RatePredictor):
    """Player-population simulation on baseline difficulty, parameters fitted by CMA-ES.

    Parameters
    ----------
    n_seeds:
        Optimiser seeds; predictions average over them (the paper: 5).
    random_state:
        Base seed of the optimisers and of the simulated cohorts.
    n_players_fit, n_players_predict:
        Cohort sizes while fitting (small: every candidate costs one simulation) and when
        predicting.
    max_evaluations:
        CMA-ES budget of simulations per seed.
    sigma0:
        Initial CMA-ES step size in the coordinates of :meth:`PopulationParams.to_vector`.
    initial:
        Start of the search (default :class:`PopulationParams`'s defaults); its fixed fields
        (boredom concentration, persistence shape) are kept.
    population:
        Fixed population parameters: skip CMA-ES and simulate with these (e.g. the truth).
    churn_weight:
        Weight ``w`` of the churn term of the loss.
    baseline_alpha:
        Ridge penalty of the baseline regression (0: the paper's least squares).
    n_jobs:
        Processes simulating the CMA-ES candidates, in scikit-learn's convention: ``1`` (or
        ``None``) only this one, ``-1`` (the default) one per CPU this process may run on,
        ``-2`` all but one, and so on; a negative ``n_jobs`` stays in this process for a fit
        too small to repay starting workers (:data:`_WORTH_A_WORKER`). The seeds' strategies
        advance in lockstep and each round's candidates are shared out
        (:mod:`sbi_churn.predictors.extended_cma`); the fit does not depend on ``n_jobs``.

    Attributes
    ----------
    baseline_:
        The fitted :class:`BaselinePredictor` giving the difficulty.
    difficulty_center_, difficulty_spread_:
        Mean and sd of the baseline pass-rate predictions over the fit sequence.
    population_params_:
        One fitted :class:`PopulationParams` per seed.
    fit_history_:
        Per seed: ``seed``, ``loss``, ``evaluations``.
    """

    def __init__(
        self,
        n_seeds: int = 5,
        random_state: int = 0,
        n_players_fit: int = 3000,
        n_players_predict: int = 20_000,
        max_evaluations: int = 300,
        sigma0: float = 0.5,
        initial: PopulationParams | None = None,
        population: PopulationParams | None = None,
        churn_weight: float = 1.0,
        baseline_alpha: float = 0.0,
        n_jobs: int | None = -1,
    ) -> None:
        self.n_seeds = n_seeds
        self.random_state = random_state
        self.n_players_fit = n_players_fit
        self.n_players_predict = n_players_predict
        self.max_evaluations = max_evaluations
        self.sigma0 = sigma0
        self.initial = initial
        self.population = population
        self.churn_weight = churn_weight
        self.baseline_alpha = baseline_alpha
        self.n_jobs = n_jobs

    # ----------------------------------------------------------------------------------------
    def difficulty(self, features: pd.DataFrame) -> np.ndarray:
        """Normalised difficulty ``(n_levels,)`` of validated features indexed by level."""
        p_hat = self.baseline_.predict_pass_rate(features, clip=False)
        return -(p_hat - self.difficulty_center_) / self.difficulty_spread_

    def _fit(self, features: pd.DataFrame, human: pd.DataFrame) -> None:
        self.baseline_ = BaselinePredictor(alpha=self.baseline_alpha, clip=False).fit(
            features.reset_index(), human.reset_index()
        )
        p_hat = self.baseline_.predict_pass_rate(features, clip=False)
        self.difficulty_center_ = float(p_hat.mean())
        spread = float(p_hat.std())
        self.difficulty_spread_ = spread if spread > 0 else 1.0
        difficulty = self.difficulty(features)
        if self.population is not None:
            self.population_params_ = [self.population] * self.n_seeds
            self.fit_history_ = []
            return
        initial = self.initial or PopulationParams()
        lower, upper = SEARCH_BOUNDS
        target_pass = human["pass_rate"].to_numpy()
        target_churn = human["churn_rate"].to_numpy()
        objective = PopulationLoss(
            difficulty=difficulty,
            observed=features.index.get_indexer(human.index),
            target_pass=target_pass,
            target_churn=target_churn,
            # Variance scaling; the floor keeps a constant target (e.g. one level) from
            # dividing by 0.
            var_pass=max(float(np.var(target_pass)), 1e-6),
            var_churn=max(float(np.var(target_churn)), 1e-8),
            churn_weight=self.churn_weight,
            fixed=initial,
            n_players=self.n_players_fit,
        )
        seeds = [self.random_state + k for k in range(self.n_seeds)]
        fits = fit_seeds(
            objective,
            seeds,
            x0=np.clip(initial.to_vector(), lower + 1e-9, upper - 1e-9),
            sigma0=self.sigma0,
            max_evaluations=self.max_evaluations,
            bounds=SEARCH_BOUNDS,
            n_jobs=n_workers(self._n_jobs(len(features)), cap=8 * len(seeds)),
        )
        self.population_params_ = [
            PopulationParams.from_vector(
                x, initial.boredom_concentration, initial.persistence_shape
            )
            for x, _, _ in fits
        ]
        self.fit_history_ = [
            {"seed": seed, "loss": loss, "evaluations": evaluations}
            for seed, (_, loss, evaluations) in zip(seeds, fits, strict=True)
        ]

    def _n_jobs(self, n_levels: int) -> int | None:
        """``n_jobs``, except 1 for an automatic (negative) one on a fit too small to share."""
        simulated = self.n_seeds * self.max_evaluations * self.n_players_fit * n_levels
        if self.n_jobs is not None and self.n_jobs < 0 and simulated < _WORTH_A_WORKER:
            return 1
        return self.n_jobs

    def _predict(self, features: pd.DataFrame, interval: float) -> pd.DataFrame:
        # Point predictions: no band, so ``interval`` has nothing to set.
        difficulty = self.difficulty(features)
        n = len(features)
        pass_rate, churn_rate, reached, pass_se, churn_se = np.zeros(
            (5, len(self.population_params_), n)
        )
        for k, params in enumerate(self.population_params_):
            simulator = PopulationSimulator(
                n, self.n_players_predict, seed=self.random_state + 1000 + k, cache=False
            )
            result = simulator.run(difficulty, params)
            pass_rate[k], churn_rate[k] = result.pass_rate, result.churn_rate
            pass_se[k], churn_se[k] = result.pass_rate_se, result.churn_rate_se
            reached[k] = result.players / self.n_players_predict
        if np.isnan(pass_rate).any():
            warnings.warn(
                "no simulated player reached some levels; their predictions use pass rate 0 and "
                "churn rate 1 (raise n_players_predict)",
                RuntimeWarning,
                stacklevel=3,
            )
        return pd.DataFrame(
            {
                "pass_rate": np.nan_to_num(pass_rate, nan=0.0).mean(axis=0),
                "churn_rate": np.nan_to_num(churn_rate, nan=1.0).mean(axis=0),
                "reached_share": reached.mean(axis=0),
                # Monte-Carlo error of the seed average: sqrt(sum_k se_k^2) / n_seeds.
                "pass_rate_mc_se": np.sqrt(np.nansum(pass_se**2, axis=0)) / len(pass_se),
                "churn_rate_mc_se": np.sqrt(np.nansum(churn_se**2, axis=0)) / len(churn_se),
            },
            index=pd.Index(features.index, name="level"),
        )

    def population_table(self) -> pd.DataFrame:
        """The fitted population parameters, one row per seed (with loss and evaluations)."""
        self._check_fitted()
        rows = [p.as_dict() for p in self.population_params_]
        table = pd.DataFrame(rows)
        if self.fit_history_:
            table = pd.concat([pd.DataFrame(self.fit_history_), table], axis=1)
        return table
