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
    levels with telemetry and their Human rows (``pass_rate``, ``churn_rate``, ``players``);
``scale_precision_``, ``residual_centre_``
    the coordinates NUTS sampled the observed residuals in: ``kappa_0`` of the data-scaled
    residuals (``None`` with pilot-centred ones) and the
    :class:`~sbi_churn.population.centring.ResidualCentre` (``None`` without).

Predictions for a sequence: each level that is a level of the fitted sequence (same position and
same features) keeps its posterior ``difficulty_eps`` draws; any other level (appended, inserted,
or with changed features) gets fresh ``eps ~ N(0, 1)`` draws, so its interval widens by exactly
the difficulty that features do not explain. Levels of the fitted sequence without telemetry are
sampled in the fit with the rest; their posterior is their prior, updated only by what the
survivors at later levels say. Intervals are posterior predictive intervals of the *observed*
rates (likelihood noise included); the mean-field rates are the ``*_latent`` columns.
"""

from __future__ import annotations

import os
import warnings
from typing import Any

import numpy as np
import pandas as pd

from ..population.typegrid import DEFAULT_GRID, TypeGrid
from ..tables.errors import SbiChurnError, SbiChurnWarning, TableError
from .base import RatePredictor
from .bayes_predictive import PredictiveMixin
from .settings import SamplerSettings, check_residual_centre, check_scale_precision

__all__ = [
    "BayesianPopulationPredictor",
    "StuckChainWarning",
    "check_residual_centre",
    "check_scale_precision",
    "choose_chain_method",
    "reclaim_compiled_code",
]


# Sampler statistics kept per draw; energy gives the E-BFMI.
_EXTRA_FIELDS = ("diverging", "num_steps", "energy")


class StuckChainWarning(SbiChurnWarning):
    """A NUTS chain did not move after warm-up and was rerun."""


def reclaim_compiled_code(fraction: float = 0.5) -> bool:
    """Clear JAX's compilation caches when this process's memory maps near Linux's limit.

    Every fit compiles its sampler, and the compiled code stays mapped: numpyro 0.22 runs a
    sampler without a progress bar through ``fori_collect``, which hands ``jax.jit`` a fresh
    wrapper of the fit's closures as a *static* argument, so JAX's caches keep every fit's
    programs alive (about 1 200 memory maps per one-chain fit here, 2 600 with four chains).
    At ``vm.max_map_count`` (65 530 by default) LLVM can no longer map code and the process
    dies with "LLVM compilation error: Cannot allocate memory", so a process fitting a few
    dozen models (cross-validation, the SBC benchmark) would stop half-way. Above
    ``fraction`` of the limit this calls :func:`jax.clear_caches` (other jitted code in the
    process compiles again on its next call) and returns True. Elsewhere than Linux, or below
    the mark, it does nothing and returns False.
    """
    try:
        with open("/proc/sys/vm/max_map_count", "rb") as f:
            limit = int(f.read())
        with open("/proc/self/maps", "rb") as f:
            used = sum(1 for _ in f)
    except (OSError, ValueError):
        return False
    if used < fraction * limit:
        return False
    import jax

    jax.clear_caches()
    return True


def choose_chain_method(num_chains: int, requested: str = "auto") -> str:
    """How to run ``num_chains`` NUTS chains here.

    ``"parallel"`` (one XLA host device per chain, both cores busy) needs
    ``--xla_force_host_platform_device_count`` before JAX starts its backend; if the backend
    is not up yet we set it, otherwise we fall back to ``"vectorized"`` (all chains in one
    batched computation on one device), which beats ``"sequential"`` on a small machine.
    """
    if requested != "auto":
        return requested
    if num_chains == 1:
        return "sequential"
    import jax
    from jax._src import xla_bridge

    if not xla_bridge.backends_are_initialized():
        flags = os.environ.get("XLA_FLAGS", "")
        if "xla_force_host_platform_device_count" not in flags:
            os.environ["XLA_FLAGS"] = (
                f"{flags} --xla_force_host_platform_device_count={num_chains}".strip()
            )
    if jax.local_device_count() >= num_chains:
        return "parallel"
    return "vectorized"


class BayesianPopulationPredictor(PredictiveMixin, RatePredictor):
    """Posterior predictive pass and churn rates from the Bayesian population model.

    Parameters
    ----------
    num_chains, num_warmup, num_samples:
        NUTS chains, warm-up and kept draws per chain.
    n_skill, max_failures:
        The type grid (:class:`~sbi_churn.population.typegrid.TypeGrid`).
    target_accept:
        NUTS target acceptance probability.
    dense_mass:
        Mass-matrix structure: ``"globals"`` (default) adapts a dense block over the global
        parameters and a diagonal over the per-level difficulties; ``True`` one dense matrix
        over everything; ``False`` a diagonal. Why the block: a dense ``(L + 13)``-square
        matrix cannot be estimated from a warm-up of a few hundred draws, and NUTS then runs
        to its tree-depth cap; the globals are few and strongly correlated (e.g. learning rate
        and persistence), while each level's difficulty is pinned by its own telemetry.
        Measured on 168 simulated levels (1 chain, 300 warm-up + 200 draws): 255 leapfrog steps
        per draw with the full dense matrix, 36 with the block, at a similar bulk ESS.
    max_tree_depth:
        NUTS tree depth cap.
    chain_method:
        ``"auto"`` (see :func:`choose_chain_method`), ``"parallel"``, ``"vectorized"`` or
        ``"sequential"``.
    position_trend:
        Add the level's position in the sequence as one more standardised covariate of the
        difficulty, ``z_l = (l - (L + 1)/2) / sd(1..L)`` with ``L`` the fitted sequence's
        length (its coefficient is the last entry of ``difficulty_coef``, prior Normal(0, 1)
        like the others). Why: levels are designed in order, and what the features miss of a
        level's difficulty drifts along the sequence; without the covariate a new level's
        residual is centred on 0, with it on the trend of the levels before it. Position is
        the slot, not the level: a level moved by :meth:`what_if` takes its new position.
    scale_precision:
        ``kappa_0`` of the observed levels' residual scale (see
        :func:`~sbi_churn.population.bayes_model.population_model`): ``None`` for the model's
        default (:data:`~sbi_churn.population.bayes_model.SCALE_PRECISION`, 100), a positive
        number, or ``"pilot"`` for the posterior median of the pass precision from a short
        pilot run (one chain, :attr:`PILOT_WARMUP` warm-up + :attr:`PILOT_DRAWS` draws, at
        the default ``kappa_0``). The model is the same either way. The pilot helps where the
        pass precision is far from 100 (on such simulated fits it removed most divergences)
        but costs a compile and 150 iterations before the step size and mass matrix adapt:
        on the bundled forecast (134 levels, pass precision about 120) it took the fit from
        142 s to 343 s, the smallest bulk ESS of a global 156 against 159. Use it when a fit
        diverges and its ``pass_precision`` is far from 100. The value used is
        ``scale_precision_``. Leave it ``None`` with ``residual_centre``.
    residual_centre:
        ``None`` (the data-scaled residuals above), ``"pilot"`` or a mapping with
        ``residual`` (one per level with telemetry, in level order), ``pass_precision`` and
        ``difficulty_sd``: sample the observed residuals *pilot-centred* (see
        :func:`~sbi_churn.population.bayes_model.population_model`), centred on what a short
        pilot run (as for ``scale_precision``) says each level's data imply, with widths that
        follow the sampled pass precision. The same model in coordinates that follow both its
        pass precision and its difficulty spread; with ``target_accept=0.95`` it met every
        diagnostics target of the 168-level benchmark where the default did not (module
        docstring of ``bayes_model``). The centre used is ``residual_centre_``; a stored model
        keeps it as numbers, so loading runs no pilot.
    seed:
        Seed of the sampler and of the predictive draws.
    progress_bar:
        Show NumPyro's progress bar.
    """

    PILOT_WARMUP = 100
    PILOT_DRAWS = 50

    def __init__(
        self,
        num_chains: int = 4,
        num_warmup: int = 1000,
        num_samples: int = 1000,
        n_skill: int = DEFAULT_GRID.n_skill,
        max_failures: int = DEFAULT_GRID.max_failures,
        target_accept: float = 0.85,
        dense_mass: bool | str = "globals",
        max_tree_depth: int = 8,
        chain_method: str = "auto",
        position_trend: bool = False,
        scale_precision: float | str | None = None,
        residual_centre: str | dict | None = None,
        seed: int = 0,
        progress_bar: bool = False,
    ) -> None:
        self.num_chains = num_chains
        self.num_warmup = num_warmup
        self.num_samples = num_samples
        self.n_skill = n_skill
        self.max_failures = max_failures
        self.target_accept = target_accept
        self.dense_mass = dense_mass
        self.max_tree_depth = max_tree_depth
        self.chain_method = chain_method
        self.position_trend = position_trend
        self.scale_precision = scale_precision
        self.residual_centre = residual_centre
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
        predicts exactly as the fitted one did. A ``"pilot"`` setting runs its pilot again (a
        stored fit keeps the numbers its pilot chose instead); stuck chains are not rerun.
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

        Checks the telemetry and the settings, records the fitted sequence, builds the model's
        arguments (``model_kwargs_``) and fixes the observed residuals' coordinates
        (``scale_precision_``, ``residual_centre_``), with a pilot run where asked.
        """
        import jax

        from ..population.bayes_model import SCALE_PRECISION
        from ..population.centring import ResidualCentre

        reclaim_compiled_code()  # the earlier fits' programs, before this one adds its own
        self.chain_method_ = choose_chain_method(self.num_chains, self.chain_method)
        raw = features.to_numpy(dtype=float)
        self.features_fit_ = raw
        self.coefficient_names_ = list(self.design_.kept_names_)
        if self.position_trend:
            self.coefficient_names_.append("level position")
        self.observed_ = _check_rates(human)
        self.observed_levels_ = self.observed_.index.to_numpy()
        kappa_0 = check_scale_precision(
            SCALE_PRECISION if self.scale_precision is None else self.scale_precision
        )
        centre = check_residual_centre(self.residual_centre, len(self.observed_levels_))
        if centre is not None and self.scale_precision is not None:
            raise SbiChurnError(
                "scale_precision and residual_centre set the observed residuals' coordinates "
                "two ways; give one of them (residual_centre follows the sampled pass "
                "precision, so it needs no kappa_0)"
            )
        self.model_kwargs_ = self._model_kwargs(self._standardise(raw))
        if kappa_0 == "pilot" or centre == "pilot":
            # A function of the data alone (and the seed), so the posterior is unchanged.
            pilot = self._sampler(self.PILOT_WARMUP, self.PILOT_DRAWS, 1, "sequential")
            pilot.run(
                jax.random.PRNGKey(self.seed + 1),
                **self.model_kwargs_,
                scale_precision=SCALE_PRECISION,
            )
            draws = {k: np.asarray(v, dtype=float) for k, v in pilot.get_samples().items()}
            if kappa_0 == "pilot":
                kappa_0 = float(np.median(draws["pass_precision"]))
            if centre == "pilot":
                at = self.model_kwargs_["observed_levels"]
                residual = draws["difficulty_eps"][:, at] * draws["difficulty_sd"][:, None]
                centre = ResidualCentre(
                    residual.mean(axis=0),
                    float(np.median(draws["pass_precision"])),
                    float(np.median(draws["difficulty_sd"])),
                )
        if centre is None:
            self.scale_precision_ = kappa_0
            self.model_kwargs_["scale_precision"] = kappa_0
        else:
            self.scale_precision_ = None
            self.model_kwargs_["residual_centre"] = centre
        self.residual_centre_ = centre

    def _sample(self) -> None:
        """NUTS on the prepared model: ``mcmc_``, ``draws_``, ``sample_stats_`` (stuck chains
        rerun once, ``rerun_chains_``, ``stuck_chains_``)."""
        import jax

        self.mcmc_ = self._sampler(
            self.num_warmup, self.num_samples, self.num_chains, self.chain_method_
        )
        self.mcmc_.run(
            jax.random.PRNGKey(self.seed), extra_fields=_EXTRA_FIELDS, **self.model_kwargs_
        )
        self.draws_ = _to_host(self.mcmc_.get_samples(group_by_chain=True))
        self.sample_stats_ = _to_host(self.mcmc_.get_extra_fields(group_by_chain=True))
        self.rerun_chains_, self.stuck_chains_ = [], []
        self._rerun_stuck_chains()

    def _finish(self) -> None:
        """The fitted state derived from the draws: ``samples_`` and every level's latent rates."""
        self.samples_ = {k: v.reshape(-1, *v.shape[2:]) for k, v in self.draws_.items()}
        self._complete_latent_rates(self.features_fit_)

    def _sampler(self, warmup: int, draws: int, chains: int, chain_method: str) -> Any:
        """An unrun ``numpyro.infer.MCMC`` of NUTS on the population model."""
        from numpyro.infer import MCMC, NUTS, init_to_median

        from ..population.bayes_model import population_model

        kernel = NUTS(
            population_model,
            dense_mass=_mass_structure(self.dense_mass),
            target_accept_prob=self.target_accept,
            max_tree_depth=self.max_tree_depth,
            # Prior medians (eps = 0) start every chain in the bulk; NumPyro's default,
            # uniform on (-2, 2) unconstrained, starts precisions at e^-2 and wastes warm-up.
            init_strategy=init_to_median(num_samples=15),
        )
        return MCMC(
            kernel,
            num_warmup=warmup,
            num_samples=draws,
            num_chains=chains,
            chain_method=chain_method,
            progress_bar=self.progress_bar,
        )

    def _rerun_stuck_chains(self) -> None:
        """Rerun, once each, the chains that did not move, from a new start.

        A chain whose every kept draw is the same had its step size collapse in warm-up (its
        start lay where the sampler could not move), so it is no sample. It is sampled again
        as one chain with its own new key (so a new prior-median start), and its draws and
        statistics replace the old ones. ``rerun_chains_`` lists the chains rerun,
        ``stuck_chains_`` those still stuck after it (the diagnostics name them).
        """
        import jax

        from ..population.bayes_model import GLOBAL_SITES
        from .chains import stuck_chain_headline, stuck_chains

        def stuck_now() -> list[int]:
            return stuck_chains({k: self.draws_[k] for k in GLOBAL_SITES})

        stuck = stuck_now() if self.num_samples > 1 else []
        if not stuck:
            return
        n = self.num_chains
        for chain in stuck:
            rerun = self._sampler(self.num_warmup, self.num_samples, 1, "sequential")
            key = jax.random.fold_in(jax.random.PRNGKey(self.seed), 1 + chain)
            rerun.run(key, extra_fields=_EXTRA_FIELDS, **self.model_kwargs_)
            draws = _to_host(rerun.get_samples(group_by_chain=True))
            stats = _to_host(rerun.get_extra_fields(group_by_chain=True))
            for store, new in ((self.draws_, draws), (self.sample_stats_, stats)):
                for name, values in new.items():
                    store[name][chain] = values[0]
        self.rerun_chains_ = stuck
        self.stuck_chains_ = stuck_now()
        moved = [c for c in stuck if c not in self.stuck_chains_]
        message = stuck_chain_headline(stuck, n)
        outcome = (
            "it was rerun once from a new start and moved"
            if not self.stuck_chains_
            else f"rerun once from a new start, chain(s) {self.stuck_chains_} still did not move"
            + (f" (chain(s) {moved} did)" if moved else "")
        )
        warnings.warn(f"{message} (its warm-up failed); {outcome}", StuckChainWarning, stacklevel=5)

    def _complete_latent_rates(self, raw: np.ndarray) -> None:
        """Mean-field rates of every fitted level, where sampling stopped at the last observed.

        The model computes the rates only through the last level with telemetry (the later
        ones cannot change the likelihood); the levels after it get theirs from each draw's
        difficulty here, in one batched pass, so ``*_rate_latent`` cover the whole sequence.
        """
        if self.samples_["pass_rate_latent"].shape[-1] == len(raw):
            return
        n_chains, per_chain = self.draws_["difficulty_sd"].shape[:2]
        index = np.arange(n_chains * per_chain).reshape(n_chains, per_chain)
        latent = self._latent(raw, self.samples_["difficulty_eps"][index], index)
        for name, values in latent.items():
            dtype = self.draws_[f"{name}_latent"].dtype
            self.draws_[f"{name}_latent"] = values.astype(dtype)
            self.samples_[f"{name}_latent"] = self.draws_[f"{name}_latent"].reshape(
                n_chains * per_chain, -1
            )

    def _model_kwargs(self, x_std: np.ndarray) -> dict[str, Any]:
        from ..population.typegrid import TypeGrid

        obs = self.observed_
        players = obs["players"].to_numpy(dtype=float) if "players" in obs else None
        return {
            "features": x_std,
            "observed_levels": self.observed_levels_ - 1,
            "pass_rate": obs["pass_rate"].to_numpy(dtype=float),
            "churn_rate": obs["churn_rate"].to_numpy(dtype=float),
            "players": players,
            "grid": TypeGrid(self.n_skill, self.max_failures),
        }

    def _standardise(self, raw: np.ndarray) -> np.ndarray:
        """Standardised covariates ``(L, F)`` of a sequence, ``(L, F + 1)`` with the position."""
        x = self.design_.transform(raw)
        if not self.position_trend:
            return x
        fitted = np.arange(1, len(self.features_fit_) + 1)
        position = (np.arange(1, len(raw) + 1) - fitted.mean()) / max(float(fitted.std()), 1.0)
        return np.column_stack([x, position])

    def log_likelihood(self) -> dict[str, np.ndarray]:
        """Pointwise log-likelihood of the telemetry, ``(n_chains, n_draws, n_obs)`` per site.

        Sites ``pass_rate_obs`` and ``churn_rate_obs`` (the latter on the count scale when the
        Human table has ``players``), in the order of :attr:`observed_levels_`. Scored from
        the stored mean-field rates (``*_rate_latent``) with the model's own likelihood, so the
        mean field is not evaluated again.
        """
        from ..population.bayes_model import churn_observation, observation_distributions

        self._check_fitted()
        kw = self.model_kwargs_
        at = np.asarray(kw["observed_levels"])
        draws = self.draws_
        players = kw["players"]
        pass_dist, churn_dist = observation_distributions(
            draws["pass_rate_latent"][..., at],
            draws["churn_rate_latent"][..., at],
            draws["pass_precision"][..., None],
            draws["churn_precision"][..., None],
            players,
        )
        return {
            "pass_rate_obs": np.asarray(pass_dist.log_prob(kw["pass_rate"])),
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


def _mass_structure(dense_mass: bool | str) -> bool | list[tuple[str, ...]]:
    """NumPyro's ``dense_mass`` for the predictor's setting (see the class docstring)."""
    from ..population.bayes_model import GLOBAL_SITES

    if dense_mass == "globals":
        return [tuple(GLOBAL_SITES)]
    if isinstance(dense_mass, bool):
        return dense_mass
    raise SbiChurnError(f"dense_mass must be True, False or 'globals'; got {dense_mass!r}")


def _to_host(arrays: dict) -> dict[str, np.ndarray]:
    """Device arrays to numpy in one transfer."""
    import jax

    return {k: np.array(v) for k, v in jax.device_get(dict(arrays)).items()}  # writable copies


def _check_rates(human: pd.DataFrame) -> pd.DataFrame:
    """Human rows the likelihood can score; rates of exactly 0 or 1 need ``players``."""
    columns = ["pass_rate", "churn_rate"]
    has_players = "players" in human and human["players"].notna().all()
    if "players" in human and not has_players:
        level = int(human.index[human["players"].isna()][0])
        raise TableError(
            "players is missing for some levels",
            source="human",
            level=level,
            column="players",
            expected="a player count for every level, or no players column",
        )
    if has_players:
        columns.append("players")
        bad = human["players"] < 1
        if bad.any():
            raise TableError(
                f"players is {human.loc[bad, 'players'].iloc[0]}",
                source="human",
                level=int(human.index[bad][0]),
                column="players",
                expected="at least one player per level with telemetry",
            )
    for column in ("pass_rate",) if has_players else ("pass_rate", "churn_rate"):
        edge = (human[column] <= 0) | (human[column] >= 1)
        if edge.any():
            level = int(human.index[edge][0])
            raise TableError(
                f"{column} is exactly {human.loc[level, column]:g}, which a Beta likelihood "
                "cannot score",
                source="human",
                level=level,
                column=column,
                expected="rates strictly inside (0, 1); give a players column to use a "
                "Beta-binomial churn likelihood",
            )
    if len(human) < 2:
        raise SbiChurnError("the Bayesian model needs telemetry for at least two levels")
    return human[columns].astype(float)
