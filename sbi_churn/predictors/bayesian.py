"""The Bayesian population predictor: NUTS on the NumPyro population model.

The model is :func:`~sbi_churn.population.bayes_model.population_model`.

Fitted state (scikit-learn style, trailing underscore):

``mcmc_``
    the :class:`numpyro.infer.MCMC` object (settings such as ``num_chains``; the draws are read
    from ``draws_``; not run in a fit rebuilt by :meth:`BayesianPopulationPredictor.restore`);
``draws_``, ``sample_stats_``
    posterior draws and sampler statistics (``diverging``, ``num_steps``, ``energy``) as numpy
    arrays ``(n_chains, n_draws, ...)``, copied off the devices once after sampling (JAX
    operations on the device-sharded originals would each compile a program);
``samples_``
    dict of posterior draws, chains flattened, each ``(n_chains * n_draws, ...)``;
``design_``
    the features kept and their standardisation, from the released levels
    (:class:`~sbi_churn.predictors.design.ReleasedDesign`, shared with the other predictors);
``features_fit_``
    the fitted sequence's raw features ``(L, F)``, to recognise its levels in ``predict``;
``coefficient_names_``
    what each entry of ``difficulty_coef`` multiplies: the kept feature names, then
    ``"level position"`` with ``position_trend``;
``observed_levels_``, ``observed_``
    levels with telemetry and their Human rows (``pass_rate``, ``churn_rate``, ``players``).

Predictions for a sequence: each level that is a level of the fitted sequence (same position
and same features) keeps its posterior ``difficulty_eps`` draws; any other level (appended,
inserted, or with changed features) gets fresh ``eps ~ N(0, 1)`` draws, so its interval widens
by exactly the difficulty that features do not explain. Levels of the fitted sequence without
telemetry are sampled in the fit with the rest, their posterior updated only by what the
survivors at later levels say; those after the last level with telemetry are drawn from their
prior after sampling (nothing observed depends on them). A level with telemetry has no sampled
residual: its difficulty is solved from its pass rate in every draw (the model's docstring).
Intervals are posterior predictive intervals of the *observed* rates (likelihood noise
included); the mean-field rates are the ``*_latent`` columns.

Why one module of some 450 lines: a third of it is the class docstring, which documents every
constructor parameter; the sampler itself is :mod:`~sbi_churn.predictors.nuts`, the
predictive draws :mod:`~sbi_churn.predictors.bayes_predictive`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from ..population.typegrid import DEFAULT_GRID, TypeGrid
from ..tables.errors import SbiChurnError
from .base import RatePredictor, beta_scorable_telemetry, check_fit_inputs
from .bayes_predictive import PredictiveMixin
from .design import ReleasedDesign
from .nuts import (
    StuckChainWarning,
    choose_chain_method,
    mass_structure,
    nuts_sampler,
    reclaim_compiled_code,
    rerun_stuck_chains,
    run_chains,
    run_chains_in_processes,
    sample_chains,
)
from .nuts_start import mode_start
from .settings import SamplerSettings

__all__ = [
    "BayesianPopulationPredictor",
    "StuckChainWarning",
    "choose_chain_method",
    "reclaim_compiled_code",
]


class BayesianPopulationPredictor(PredictiveMixin, RatePredictor):
    """Posterior predictive pass and churn rates from the Bayesian population model.

    Parameters
    ----------
    num_chains, num_warmup, num_samples:
        NUTS chains, warm-up and kept draws per chain.
    n_skill, max_failures, exact_attempts:
        The type grid (:class:`~sbi_churn.population.typegrid.TypeGrid`).
    target_accept:
        NUTS target acceptance probability.
    dense_mass:
        Mass-matrix structure: ``"globals"`` (default) adapts a dense block over the global
        parameters and a diagonal over the residuals of levels without telemetry; ``True``
        one dense matrix over everything; ``False`` a diagonal. Why the block: the globals are
        few and strongly correlated (e.g. learning rate and persistence), while the residuals
        of levels without telemetry are about independent of each other, and a dense matrix
        over all of them cannot be estimated from a warm-up of a few hundred draws.
    max_tree_depth:
        NUTS tree depth cap.
    chain_method:
        ``"auto"`` (see :func:`choose_chain_method`), ``"processes"`` (a worker process a
        core, :func:`~sbi_churn.predictors.nuts.run_chains_in_processes`), ``"sequential"``
        (this process, :func:`~sbi_churn.predictors.nuts.sample_chains`), or NumPyro's
        ``MCMC`` with its ``"parallel"`` or ``"vectorized"``.
    position_trend:
        Add the level's position in the sequence as one more standardised covariate of the
        difficulty, ``z_l = (l - (L + 1)/2) / sd(1..L)`` with ``L`` the fitted sequence's
        length (its coefficient is the last entry of ``difficulty_coef``, with the prior of the
        others, ``F`` counting it). Why: levels are designed in order, and what the features
        miss of a level's difficulty drifts along the sequence; without the covariate a new level's
        residual is centred on 0, with it on the trend of the levels before it. Position is
        the slot, not the level: a level moved by :meth:`what_if` takes its new position.
    seed:
        Seed of the sampler and of the predictive draws.
    progress_bar:
        Show a progress bar of each chain's iterations (NumPyro's, for its own chain methods).
    """

    def __init__(
        self,
        num_chains: int = 4,
        num_warmup: int = 1000,
        num_samples: int = 1000,
        n_skill: int = DEFAULT_GRID.n_skill,
        max_failures: int = DEFAULT_GRID.max_failures,
        exact_attempts: int = DEFAULT_GRID.exact_attempts,
        target_accept: float = 0.85,
        dense_mass: bool | str = "globals",
        max_tree_depth: int = 8,
        chain_method: str = "auto",
        position_trend: bool = False,
        seed: int = 0,
        progress_bar: bool = False,
    ) -> None:
        self.num_chains = num_chains
        self.num_warmup = num_warmup
        self.num_samples = num_samples
        self.n_skill = n_skill
        self.max_failures = max_failures
        self.exact_attempts = exact_attempts
        self.target_accept = target_accept
        self.dense_mass = dense_mass
        self.max_tree_depth = max_tree_depth
        self.chain_method = chain_method
        self.position_trend = position_trend
        self.seed = seed
        self.progress_bar = progress_bar

    @classmethod
    def from_settings(
        cls, sampler: SamplerSettings, grid: TypeGrid = DEFAULT_GRID, **params: Any
    ) -> BayesianPopulationPredictor:
        """A predictor with ``sampler``'s settings (a
        :class:`~sbi_churn.predictors.settings.SamplerSettings`), the type ``grid`` and any
        other parameters in ``params``."""
        return cls(
            **sampler.predictor_params(),
            n_skill=grid.n_skill,
            max_failures=grid.max_failures,
            exact_attempts=grid.exact_attempts,
            **params,
        )

    # -- fitting ---------------------------------------------------------------------------

    def _fit(self, features: pd.DataFrame, human: pd.DataFrame) -> None:
        self._prepare(features, human)
        self._sample()
        self._finish()

    def restore(
        self,
        features: pd.DataFrame,
        human: pd.DataFrame,
        draws: dict[str, np.ndarray],
        sample_stats: dict[str, np.ndarray],
    ) -> BayesianPopulationPredictor:
        """Rebuild a fit from its posterior draws without sampling; returns ``self``.

        What :func:`~sbi_churn.inference.model_store.load_model` does with a stored fit.
        ``features`` and ``human`` are the tables the fit was made on, ``draws`` its posterior
        draws by site, each ``(num_chains, num_samples, ...)``, and ``sample_stats`` its
        sampler statistics (``diverging``, ``num_steps``, ``energy``; any may be missing). The
        inputs go through the steps of ``fit`` but the sampling (validation, the released-level
        design, the checks, standardisation and model arguments), so the rebuilt predictor
        predicts exactly as the fitted one did; stuck chains are not rerun.
        """
        features, human = self._start_fit(features, human)
        self._prepare(features, human)
        shapes = {np.shape(v)[:2] for v in draws.values()}
        if shapes != {(self.num_chains, self.num_samples)}:
            raise SbiChurnError(
                f"the stored posterior has draws {sorted(shapes)} (chains, draws) but the "
                f"stored settings say {self.num_chains} chains x {self.num_samples} draws"
            )
        # Not run: its settings (num_chains, chain_method, ...) describe the fit all the same.
        self.mcmc_ = self._sampler(
            self.num_warmup, self.num_samples, self.num_chains, self.chain_method_
        )
        self.draws_ = {k: np.array(v) for k, v in draws.items()}  # writable copies
        self.sample_stats_ = {k: np.array(v) for k, v in sample_stats.items()}
        self.rerun_chains_, self.stuck_chains_ = [], []
        self._finish()
        return self

    def _prepare(self, features: pd.DataFrame, human: pd.DataFrame) -> None:
        """Every step of a fit before sampling, shared by ``fit`` and :meth:`restore`.

        Checks the telemetry and the settings, records the fitted sequence and builds the
        model's arguments (``model_kwargs_``).
        """
        reclaim_compiled_code()  # the earlier fits' programs, before this one adds its own
        self.chain_method_ = choose_chain_method(self.num_chains, self.chain_method)
        raw = features.to_numpy(dtype=float)
        self.features_fit_ = raw
        self.coefficient_names_ = list(self.design_.kept_names_)
        if self.position_trend:
            self.coefficient_names_.append("level position")
        self.observed_ = beta_scorable_telemetry(human)
        self.observed_levels_ = self.observed_.index.to_numpy()
        self.model_kwargs_ = self._model_kwargs(self._standardise(raw))

    def _sample(self) -> None:
        """NUTS on the prepared model: ``mcmc_``, ``draws_``, ``sample_stats_`` (stuck chains
        rerun once, ``rerun_chains_``, ``stuck_chains_``)."""
        import jax

        from ..population.bayes_model import population_model

        self.start_ = mode_start(
            population_model,
            self.model_kwargs_,
            seed=self.seed,
            dense_blocks=mass_structure(self.dense_mass),
        )
        self.mcmc_ = self._sampler(
            self.num_warmup,
            self.num_samples,
            self.num_chains,
            self.chain_method_,
            self.start_.inverse_mass,
        )
        key = jax.random.PRNGKey(self.seed)
        starts = self.start_.starts(self.num_chains, self.seed)
        settings = self._sampler_settings(
            self.num_warmup, self.num_samples, self.start_.inverse_mass
        )
        keys = jax.random.split(key, self.num_chains)
        # starts() leaves out the chain axis of one chain, as NumPyro's MCMC wants it.
        by_chain = starts if self.num_chains > 1 else {k: v[None] for k, v in starts.items()}
        # mcmc_ is run by NumPyro's own chain methods only; otherwise it holds the settings.
        if self.chain_method_ == "processes":
            self.draws_, self.sample_stats_ = run_chains_in_processes(
                settings, keys, self.model_kwargs_, by_chain
            )
        elif self.chain_method_ == "sequential":
            self.draws_, self.sample_stats_ = sample_chains(
                settings, keys, self.model_kwargs_, by_chain
            )
        else:
            self.draws_, self.sample_stats_ = run_chains(
                self.mcmc_, key, self.model_kwargs_, starts
            )
        self.rerun_chains_, self.stuck_chains_ = [], []
        if self.num_samples > 1:  # one draw a chain cannot tell a stuck chain
            self.rerun_chains_, self.stuck_chains_ = rerun_stuck_chains(
                self.draws_,
                self.sample_stats_,
                lambda chain_key, start: sample_chains(
                    settings,
                    chain_key[None],
                    self.model_kwargs_,
                    {k: v[None] for k, v in start.items()},
                ),
                key,
                lambda chain: self.start_.starts(1, self.seed + 1 + chain),
            )

    def _finish(self) -> None:
        """The fitted state derived from the draws: ``samples_`` and every level's latent rates."""
        self.samples_ = {k: v.reshape(-1, *v.shape[2:]) for k, v in self.draws_.items()}
        self._complete_latent_rates(self.features_fit_)

    def _sampler(
        self, warmup: int, draws: int, chains: int, chain_method: str, inverse_mass: Any = None
    ) -> Any:
        """An unrun ``numpyro.infer.MCMC`` of NUTS on the population model, its warm-up from
        ``inverse_mass`` (identity if None); for ``"processes"`` one that runs its chains
        one after another (each worker process runs such a sampler)."""
        method = "sequential" if chain_method == "processes" else chain_method
        return nuts_sampler(
            chains=chains,
            chain_method=method,
            **self._sampler_settings(warmup, draws, inverse_mass),
        )

    def _sampler_settings(self, warmup: int, draws: int, inverse_mass: Any) -> dict[str, Any]:
        """:func:`~sbi_churn.predictors.nuts.nuts_sampler`'s arguments but the chains'."""
        from ..population.bayes_model import population_model

        return {
            "model": population_model,
            "warmup": warmup,
            "draws": draws,
            "dense_mass": self.dense_mass,
            "target_accept": self.target_accept,
            "max_tree_depth": self.max_tree_depth,
            "progress_bar": self.progress_bar,
            "inverse_mass": inverse_mass,
        }

    def _complete_latent_rates(self, raw: np.ndarray) -> None:
        """Residuals and mean-field rates of every fitted level, where the model stopped at
        the last observed one.

        The model covers the levels through the last one with telemetry (a later level cannot
        change the likelihood, so its posterior is its prior). Here each draw gets fresh
        ``difficulty_eps ~ N(0, 1)`` for the later levels (seeded by ``seed``) and their
        difficulty and rates from one batched mean-field pass over the whole sequence, so
        every per-level site covers the fitted sequence.
        """
        through = self.draws_["difficulty_eps"].shape[-1]
        if through == len(raw):
            return
        n_chains, per_chain = self.draws_["difficulty_sd"].shape[:2]
        rng = np.random.default_rng([self.seed, 3])
        prior_eps = rng.standard_normal((n_chains, per_chain, len(raw) - through))
        eps = np.concatenate([self.draws_["difficulty_eps"], prior_eps], axis=-1)
        index = np.arange(n_chains * per_chain).reshape(n_chains, per_chain)
        latent = self._latent(raw, eps, index)
        self.draws_["difficulty_eps"] = eps.astype(self.draws_["difficulty_eps"].dtype)
        extended = [
            "difficulty",
            *(f"{k}_latent" for k in ("pass_rate", "pass_rate_sq", "churn_rate")),
        ]
        for name in extended:
            # The modelled levels keep the model's own values (an observed level's rate
            # equals its telemetry exactly); the later ones come from the whole sequence.
            fitted = self.draws_[name]
            tail = latent[name.removesuffix("_latent")][..., through:].astype(fitted.dtype)
            self.draws_[name] = np.concatenate([fitted, tail], axis=-1)
        for name in ("difficulty_eps", *extended):
            self.samples_[name] = self.draws_[name].reshape(n_chains * per_chain, -1)

    def _model_kwargs(self, x_std: np.ndarray) -> dict[str, Any]:
        obs = self.observed_
        players = obs["players"].to_numpy(dtype=float) if "players" in obs else None
        return {
            "features": x_std,
            "observed_levels": self.observed_levels_ - 1,
            "pass_rate": obs["pass_rate"].to_numpy(dtype=float),
            "churn_rate": obs["churn_rate"].to_numpy(dtype=float),
            "players": players,
            "grid": self._grid(),
        }

    def _grid(self) -> TypeGrid:
        """The type grid of the predictor's settings (a bad one raises naming it)."""
        try:
            return TypeGrid(self.n_skill, self.max_failures, self.exact_attempts)
        except (TypeError, ValueError) as error:
            raise SbiChurnError(f"bad type grid: {error}") from None

    def _standardise(self, raw: np.ndarray) -> np.ndarray:
        """Standardised covariates ``(L, F)`` of a sequence, ``(L, F + 1)`` with the position."""
        return _covariates(self.design_, raw, len(self.features_fit_), self.position_trend)

    def prior_predictive(
        self,
        features: pd.DataFrame,
        human: pd.DataFrame,
        *,
        draws: int = 200,
        seed: int = 0,
        fixed: dict[str, Any] | None = None,
    ) -> Any:
        """The rates the model expects on this sequence *before* its telemetry: a
        :class:`~sbi_churn.population.prior_check.PriorPredictiveCheck` of ``draws`` prior
        predictive draws, on the covariates ``fit(features, human)`` would standardise (the
        released levels of ``human`` fix the standardisation; their rates are not used), with
        the parameters in ``fixed`` held at their values. The predictor is left as it was (no
        fit)."""
        from ..population.prior_check import prior_predictive_check

        features, human = check_fit_inputs(features, human)
        raw = features.to_numpy(dtype=float)
        design = ReleasedDesign().fit(features, human.index)
        x = _covariates(design, raw, len(raw), self.position_trend)
        return prior_predictive_check(x, draws=draws, grid=self._grid(), seed=seed, fixed=fixed)

    def log_likelihood(self) -> dict[str, np.ndarray]:
        """Pointwise log-likelihood of the telemetry, ``(n_chains, n_draws, n_obs)`` per site.

        Sites ``pass_rate_obs`` (the density of the observed pass rate given the globals and
        the earlier levels' telemetry, its level's residual integrated out: the model's change
        of variables) and
        ``churn_rate_obs`` (on the count scale when the Human table has ``players``), in the
        order of :attr:`observed_levels_`. Read from the draws (``pass_rate_log_density``) and
        scored from the stored mean-field churn rates, so the mean field is not evaluated
        again.
        """
        from ..population.bayes_model import churn_distribution, churn_observation

        self._check_fitted()
        kw = self.model_kwargs_
        at = np.asarray(kw["observed_levels"])
        draws = self.draws_
        players = kw["players"]
        churn_dist = churn_distribution(
            draws["churn_rate_latent"][..., at], draws["churn_precision"][..., None], players
        )
        return {
            "pass_rate_obs": np.asarray(draws["pass_rate_log_density"], dtype=float),
            "churn_rate_obs": np.asarray(
                churn_dist.log_prob(churn_observation(kw["churn_rate"], players))
            ),
        }

    def diagnostics(self) -> dict[str, float]:
        """Divergences, mean leapfrog steps per draw, worst R-hat and bulk ESS of globals."""
        from numpyro.diagnostics import summary

        from ..population.bayes_model import GLOBAL_SITES

        self._check_fitted()
        extra = self.sample_stats_
        stats = summary(self.draws_)
        rhat = [np.max(stats[k]["r_hat"]) for k in GLOBAL_SITES]
        ess = [np.min(stats[k]["n_eff"]) for k in GLOBAL_SITES]
        return {
            "divergences": int(np.sum(extra["diverging"])),
            "mean_steps": float(np.mean(extra["num_steps"])),
            "max_rhat": float(np.max(rhat)),
            "min_bulk_ess": float(np.min(ess)),
        }


def _covariates(design: Any, raw: np.ndarray, n_fitted: int, position_trend: bool) -> np.ndarray:
    """``design``'s standardised features of ``raw`` ``(L, F)``, with the level's position
    (centred and scaled over the ``n_fitted`` levels of the fitted sequence) as a last column
    where ``position_trend``."""
    x = design.transform(raw)
    if not position_trend:
        return x
    fitted = np.arange(1, n_fitted + 1)
    position = (np.arange(1, len(raw) + 1) - fitted.mean()) / max(float(fitted.std()), 1.0)
    return np.column_stack([x, position])
