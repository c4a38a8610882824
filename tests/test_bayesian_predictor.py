"""The Bayesian population predictor: interface, predictive draws, what-if, recovery, errors.

One small fit (simulated from the model itself) serves every test in this module, so the file
stays within a couple of minutes; heavier recovery checks are in test_bayesian_recovery.py.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from sbi_churn.population.bayes_model import (
    GLOBAL_SITES,
    POPULATION_SITES,
    population_params,
    simulate_dataset,
    skill_scale,
)
from sbi_churn.population.typegrid import TypeGrid, level_rates
from sbi_churn.predictors.bayesian import BayesianPopulationPredictor
from sbi_churn.tables.errors import NotFittedError, SbiChurnError, TableError

GRID = TypeGrid(n_skill=6, max_failures=12)
N_LEVELS, HELD_OUT = 30, (5, 12, 19, 26, 30)


def _small_model(**kwargs) -> BayesianPopulationPredictor:
    options = dict(
        num_chains=2,
        num_warmup=150,
        num_samples=150,
        n_skill=GRID.n_skill,
        max_failures=GRID.max_failures,
        seed=1,
    )
    options.update(kwargs)
    return BayesianPopulationPredictor(**options)


@pytest.fixture(scope="module")
def fitted():
    features, human, truth = simulate_dataset(N_LEVELS, 2, seed=11, grid=GRID)
    train = human[~human.level.isin(HELD_OUT)]
    model = _small_model().fit(features, train)
    return model, features, human, truth


def test_predict_returns_ordered_intervals_for_every_level(fitted):
    model, features, _, _ = fitted
    table = model.predict(features, interval=0.9)
    assert list(table.index) == list(range(1, N_LEVELS + 1))
    for name in ("pass_rate", "churn_rate"):
        assert np.all(table[f"{name}_lo"] <= table[name])
        assert np.all(table[name] <= table[f"{name}_hi"])
        assert np.all((table[f"{name}_lo"] >= 0) & (table[f"{name}_hi"] <= 1))
    narrow = model.predict(features, interval=0.5)
    assert np.all(
        narrow.pass_rate_hi - narrow.pass_rate_lo <= table.pass_rate_hi - table.pass_rate_lo
    )


def test_predict_draws_gives_the_draw_by_level_arrays_predict_summarises(fitted):
    model, features, _, _ = fitted
    table, draws = model.predict(features), model.predict_draws(features)
    assert set(draws) == {"pass_rate", "churn_rate"}
    assert draws["pass_rate"].shape == (model.num_chains * model.num_samples, N_LEVELS)
    np.testing.assert_allclose(draws["churn_rate"].mean(axis=0), table.churn_rate)


def test_appended_level_draws_its_residual_from_the_prior_and_is_wider(fitted):
    model, features, _, _ = fitted
    extra = pd.DataFrame({"level": [N_LEVELS + 1], "x1": [0.0], "x2": [0.0]})
    longer = pd.concat([features, extra], ignore_index=True)
    table = model.predict(longer)
    width = table.pass_rate_hi - table.pass_rate_lo
    observed = [lv for lv in range(1, N_LEVELS + 1) if lv not in HELD_OUT]
    assert len(table) == N_LEVELS + 1
    assert width.iloc[-1] > width.loc[observed].median()


def test_held_out_levels_are_covered_by_90_percent_predictive_intervals(fitted):
    model, features, human, _ = fitted
    table = model.predict(features, interval=0.9).loc[list(HELD_OUT)]
    obs = human.set_index("level").loc[list(HELD_OUT)]
    hits = np.r_[
        (obs.pass_rate >= table.pass_rate_lo) & (obs.pass_rate <= table.pass_rate_hi),
        (obs.churn_rate >= table.churn_rate_lo) & (obs.churn_rate <= table.churn_rate_hi),
    ]
    # 10 intervals, each covering with probability 0.9 if calibrated: fewer than 6 hits has
    # probability below 0.2 % under Binomial(10, 0.9).
    assert hits.sum() >= 6
    assert stats.binom.cdf(5, hits.size, 0.9) < 0.002


def test_global_parameters_are_recovered_within_90_percent_intervals(fitted):
    model, _, _, truth = fitted
    misses = []
    for name in GLOBAL_SITES:
        draws = model.samples_[name].reshape(len(model.samples_[name]), -1)
        lo, hi = np.quantile(draws, [0.05, 0.95], axis=0)
        true = np.atleast_1d(truth[name])
        misses += [f"{name}[{i}]" for i in range(true.size) if not lo[i] <= true[i] <= hi[i]]
    n_params = sum(np.atleast_1d(truth[name]).size for name in GLOBAL_SITES)
    # Each interval misses with probability 0.1 when calibrated; allow the 99th percentile of
    # Binomial(n_params, 0.1) misses (the intervals are not independent, so this is lenient).
    allowed = int(stats.binom.ppf(0.99, n_params, 0.1))
    assert len(misses) <= allowed, f"missed {misses}"


def test_observed_difficulties_are_solved_and_the_others_are_regression_plus_residual(fitted):
    # Levels without telemetry are sampled non-centred: d_l = c (a + x_l . beta + sd_d eps_l)
    # exactly. A level with telemetry has no sampled residual: its difficulty is the one whose
    # mean-field pass rate is the observed one, in every draw, and its recorded eps is the
    # residual's posterior mean given the globals (shrunk by the sampling noise, a hair here).
    model, features, human, _ = fitted
    s = model.samples_
    x = model._standardise(features.drop(columns="level").to_numpy(dtype=float))
    scale = skill_scale(s["skill_sd"])[:, None]
    rebuilt = scale * (
        s["difficulty_intercept"][:, None]
        + s["difficulty_coef"] @ x.T
        + s["difficulty_sd"][:, None] * s["difficulty_eps"]
    )
    free = np.asarray(HELD_OUT) - 1
    observed = np.setdiff1d(np.arange(N_LEVELS), free)
    np.testing.assert_allclose(rebuilt[:, free], s["difficulty"][:, free], rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(rebuilt[:, observed], s["difficulty"][:, observed], atol=0.02)
    telemetry = human.set_index("level").pass_rate.to_numpy()[observed]
    latent = s["pass_rate_latent"][:, observed]
    np.testing.assert_allclose(latent, np.broadcast_to(telemetry, latent.shape), atol=2e-4)
    # Level 30, after the last observed one, is not sampled: its residual is a prior draw.
    assert s["difficulty_free"].shape[1] == len(HELD_OUT) - 1
    assert not {"difficulty_scaled", "pass_precision"} & set(s)


def test_latent_rates_cover_the_levels_after_the_last_observed_one(fitted):
    # Level 30 is held out, so sampling computed the mean field through level 29 only; the fit
    # fills in every level from each draw's difficulty, and that must be the mean field's own.
    model, _, _, _ = fitted
    s = model.samples_
    assert s["pass_rate_latent"].shape == s["churn_rate_latent"].shape == s["difficulty"].shape
    prior = s["difficulty_eps"][:, -1]  # drawn after sampling, one per draw
    assert abs(prior.mean()) < 0.3 and 0.75 < prior.std() < 1.25
    for i in (0, len(s["difficulty_sd"]) - 1):
        params = population_params({k: s[k][i] for k in POPULATION_SITES})
        rates = level_rates(s["difficulty"][i], params, GRID)
        for name in ("pass_rate", "churn_rate"):
            np.testing.assert_allclose(
                s[f"{name}_latent"][i], rates[name], rtol=1e-4, atol=1e-7, err_msg=name
            )


def test_retention_curve_decreases_and_brackets_its_mean(fitted):
    model, features, _, _ = fitted
    curve = model.retention_curve(features)
    assert np.all(np.diff(curve.retention.to_numpy()) < 0)
    assert np.all((curve.retention_lo <= curve.retention) & (curve.retention <= curve.retention_hi))


def test_what_if_edits_rebuild_the_sequence_and_a_hard_insert_costs_players(fitted):
    model, features, _, _ = fitted
    hard = {"x1": 4.0, "x2": -4.0}  # difficulty rises with x1 and falls with x2 in the truth
    table = model.what_if(
        features, [{"remove": 3}, {"insert": hard, "after": 10}, {"reorder": [2, 1, *range(4, 31)]}]
    )
    assert len(table) == N_LEVELS
    assert list(table.source_level.iloc[:3]) == [2, 1, 4]
    inserted = table.index[table.source_level == 0]
    assert list(inserted) == [10]  # after level 10, which sits at position 9 once 3 is removed
    # Survivors of a very hard level are the skilled and persistent: churn falls downstream.
    assert table.loc[11:, "churn_change"].mean() < 0
    mean, lo, hi = table.attrs["final_retention_change"]
    assert lo <= mean <= hi and hi < 0
    changed = model.what_if(features, [{"set_features": {"x1": 4.0}, "level": 7}])
    assert changed.loc[7, "churn_change"] > 0 and changed.loc[7, "edited"]


def test_removal_retention_changes_are_what_if_removals_batched(fitted):
    model, features, _, _ = fitted
    batched = model.removal_retention_changes(features, [3, 17], interval=0.8)
    for level in (3, 17):
        one = model.what_if(features, [{"remove": level}], interval=0.8)
        np.testing.assert_allclose(batched[level], one.attrs["final_retention_change"])
    with pytest.raises(SbiChurnError, match="level 99"):
        model.removal_retention_changes(features, [99])


def test_what_if_rejects_unknown_edits_and_missing_levels(fitted):
    model, features, _, _ = fitted
    with pytest.raises(SbiChurnError, match="unknown edit"):
        model.what_if(features, [{"swap": 1}])
    with pytest.raises(SbiChurnError, match="level 99"):
        model.what_if(features, [{"remove": 99}])
    with pytest.raises(SbiChurnError, match="every feature"):
        model.what_if(features, [{"insert": {"x1": 0.0}, "after": 1}])


def test_posterior_predictive_and_log_likelihood_have_chain_draw_shapes(fitted):
    model, _, _human, _ = fitted
    pp = model.posterior_predictive()
    shape = (model.num_chains, model.num_samples, N_LEVELS)
    assert {k: v.shape for k, v in pp.items()} == dict.fromkeys(
        ("pass_rate_obs", "churn_rate_obs", "pass_rate_latent", "churn_rate_latent"), shape
    )
    ll = model.log_likelihood()
    n_obs = N_LEVELS - len(HELD_OUT)
    assert {k: v.shape for k, v in ll.items()} == dict.fromkeys(
        ("pass_rate_obs", "churn_rate_obs"), (model.num_chains, model.num_samples, n_obs)
    )
    assert all(np.all(np.isfinite(v)) for v in ll.values())
    diag = model.diagnostics()
    assert set(diag) == {"divergences", "mean_steps", "max_rhat", "min_bulk_ess"}


def test_log_likelihood_from_stored_rates_equals_numpyro_rerunning_the_model(fitted):
    import numpyro.infer

    from sbi_churn.population.bayes_model import population_model

    model, _, _, _ = fitted
    few = {k: v[:, :5] for k, v in model.draws_.items()}  # a few draws keep it quick
    expected = numpyro.infer.log_likelihood(
        population_model, few, batch_ndims=2, **model.model_kwargs_
    )
    assert set(expected) == {"pass_rate_obs", "churn_rate_obs"}
    ours = model.log_likelihood()
    # float32: the Beta-binomial's log-gamma terms of n ~ 10^5 players are ~10^6, where float32
    # resolves 1/16; their differences cancel to ~1e-3, and their rounding stays within that.
    from scipy.special import gammaln

    n_max = float(np.max(model.model_kwargs_["players"]))
    atol = float(np.spacing(np.float32(gammaln(n_max + 1))))
    for site, values in expected.items():
        np.testing.assert_allclose(ours[site][:, :5], np.asarray(values), rtol=1e-4, atol=atol)


def test_predict_before_fit_raises_not_fitted():
    features, _, _ = simulate_dataset(5, 2, seed=0, grid=GRID)
    with pytest.raises(NotFittedError):
        _small_model().predict(features)


def test_rates_of_exactly_zero_without_players_are_refused_with_a_table_error():
    features, human, _ = simulate_dataset(6, 2, seed=0, grid=GRID, players=None)
    human.loc[2, "churn_rate"] = 0.0
    with pytest.raises(TableError, match="players"):
        _small_model().fit(features, human)


def test_human_levels_outside_the_feature_sequence_are_refused():
    features, human, _ = simulate_dataset(6, 2, seed=0, grid=GRID)
    human.loc[5, "level"] = 9
    with pytest.raises(TableError, match="level 9"):
        _small_model().fit(features, human)


def test_bad_interval_is_refused(fitted):
    model, features, _, _ = fitted
    with pytest.raises(SbiChurnError, match="interval"):
        model.predict(features, interval=1.5)


def test_position_trend_adds_the_standardised_slot_as_the_last_covariate(tmp_path):
    from sbi_churn.inference.model_store import load_model, save_model

    features, human, _ = simulate_dataset(12, 2, seed=3, grid=TypeGrid(4, 6))
    model = _small_model(
        num_chains=1, num_warmup=20, num_samples=20, n_skill=4, max_failures=6, position_trend=True
    ).fit(features, human)
    assert model.coefficient_names_ == ["x1", "x2", "level position"]
    assert model.samples_["difficulty_coef"].shape == (20, 3)
    raw = features.drop(columns="level").to_numpy(dtype=float)
    position = model._standardise(raw)[:, -1]
    assert position.mean() == pytest.approx(0.0, abs=1e-12)
    assert position.std() == pytest.approx(1.0)
    # Appended levels continue the same line: the slot, standardised on the fitted sequence.
    longer = model._standardise(np.vstack([raw, raw[:3]]))[:, -1]
    np.testing.assert_allclose(longer[:12], position)
    np.testing.assert_allclose(np.diff(longer), position[1] - position[0])
    # Every level has telemetry, so every difficulty is solved: the trend moves the residuals
    # (and the prior of new levels), not the fitted levels' rates.
    latent = model.samples_["pass_rate_latent"]
    telemetry = human["pass_rate"].to_numpy()
    np.testing.assert_allclose(latent, np.broadcast_to(telemetry, latent.shape), atol=2e-4)
    loaded = load_model(save_model(model, tmp_path / "model"))
    assert loaded.coefficient_names_ == model.coefficient_names_
    pd.testing.assert_frame_equal(loaded.predict(features), model.predict(features))


def test_the_model_takes_traced_data_as_the_sbc_benchmark_passes_them():
    # MCMC(jit_model_args=True) traces the data so one compiled sampler serves every dataset;
    # the observed levels' residual scale must then come from jnp, with the same values.
    from functools import partial

    import jax
    from numpyro.infer import MCMC, NUTS
    from numpyro.infer.util import log_density

    from sbi_churn.population.bayes_model import population_model

    model = partial(population_model, grid=GRID)
    features, human, _ = simulate_dataset(8, 1, seed=3, grid=GRID)
    x = features.to_numpy(dtype=float)
    pass_rate, churn_rate = human["pass_rate"].to_numpy(), human["churn_rate"].to_numpy()
    mcmc = MCMC(NUTS(model), num_warmup=3, num_samples=3, progress_bar=False, jit_model_args=True)
    mcmc.run(jax.random.PRNGKey(0), x, None, pass_rate, churn_rate)
    point = {k: v[0] for k, v in mcmc.get_samples().items()}

    def density(rates):
        return log_density(model, (x, None, rates, churn_rate), {}, point)[0]

    np.testing.assert_allclose(jax.jit(density)(pass_rate), density(pass_rate), rtol=1e-5)


def test_sampler_settings_reach_the_predictor_whole_and_bad_ones_are_named():
    from sbi_churn.population.typegrid import TypeGrid
    from sbi_churn.predictors.settings import SamplerSettings

    sampler = SamplerSettings(chains=2, warmup=30, draws=20, seed=3)
    model = BayesianPopulationPredictor.from_settings(sampler, TypeGrid(6, 12), position_trend=True)
    params = model.get_params()
    assert (params["num_chains"], params["num_warmup"], params["num_samples"]) == (2, 30, 20)
    assert (params["seed"], params["position_trend"]) == (3, True)
    assert (params["n_skill"], params["max_failures"], params["exact_attempts"]) == (6, 12, 16)
    assert "2 chains x (30 warm-up + 20 draws), seed 3" in sampler.describe()
    assert sampler.replace(seed=9).seed == 9
    for bad, name in (
        ({"chains": 0}, "chains"),
        ({"target_accept": 1.0}, "target_accept"),
        ({"max_tree_depth": 0}, "max_tree_depth"),
        ({"seed": 1.5}, "seed"),
    ):
        with pytest.raises(SbiChurnError, match=name):
            SamplerSettings(**bad)
