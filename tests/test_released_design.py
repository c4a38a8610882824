"""Features the released levels cannot inform, extrapolated levels, and chains that never move.

The design every predictor sees is fitted on the released levels: standardisation statistics
from them alone, features that barely vary on them left out with a warning, and new levels
outside their range flagged. A NUTS chain whose step size collapsed is named and rerun.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sbi_churn.inference import arviz_compat as azc
from sbi_churn.inference.diagnostics import diagnose, stuck_chains
from sbi_churn.population.bayes_model import simulate_dataset
from sbi_churn.population.typegrid import TypeGrid
from sbi_churn.predictors.baseline import BaselinePredictor
from sbi_churn.predictors.bayesian import BayesianPopulationPredictor, StuckChainWarning
from sbi_churn.predictors.design import (
    MIN_VARYING_LEVELS,
    ReleasedDesign,
    UninformativeFeatureWarning,
)
from sbi_churn.tables.errors import SbiChurnError

GRID = TypeGrid(n_skill=6, max_failures=12)
N_LEVELS, N_RELEASED = 30, 24


def _with_saturating_feature(features: pd.DataFrame) -> pd.DataFrame:
    """A best-run-like feature: 1.0 on every released level, below 1 on the new ones."""
    out = features.copy()
    out["best_run"] = 1.0
    out.loc[out.level > N_RELEASED, "best_run"] = np.linspace(0.75, 0.85, N_LEVELS - N_RELEASED)
    return out


@pytest.fixture(scope="module")
def world():
    features, human, _ = simulate_dataset(N_LEVELS, 2, seed=5, grid=GRID)
    return features, human[human.level <= N_RELEASED]


def _small(**kwargs) -> BayesianPopulationPredictor:
    options = dict(num_chains=2, num_warmup=80, num_samples=60, n_skill=6, max_failures=12, seed=3)
    return BayesianPopulationPredictor(**{**options, **kwargs})


def test_standardisation_comes_from_the_released_levels_only(world):
    features, released = world
    design = ReleasedDesign().fit(features.set_index("level"), released.set_index("level").index)
    x = features[features.level <= N_RELEASED][["x1", "x2"]].to_numpy()
    np.testing.assert_allclose(design.mean_, x.mean(axis=0))
    np.testing.assert_allclose(design.scale_, x.std(axis=0))
    moved = features.copy()
    moved.loc[moved.level > N_RELEASED, "x1"] += 50.0  # new levels change, released do not
    again = ReleasedDesign().fit(moved.set_index("level"), released.set_index("level").index)
    np.testing.assert_array_equal(again.mean_, design.mean_)
    np.testing.assert_array_equal(again.scale_, design.scale_)


def test_a_feature_nearly_constant_on_released_levels_is_dropped_with_a_warning(world):
    features, released = world
    table = _with_saturating_feature(features).set_index("level")
    # A few released levels off the common value are still too few to inform a coefficient.
    table.loc[1 : MIN_VARYING_LEVELS - 1, "best_run"] = 0.9
    with pytest.warns(UninformativeFeatureWarning, match="'best_run' is left out"):
        design = ReleasedDesign().fit(table, released.set_index("level").index)
    assert design.dropped_ == ["best_run"]
    assert design.kept_names_ == ["x1", "x2"]
    assert design.transform(table.to_numpy()).shape == (N_LEVELS, 2)


def test_no_varying_feature_is_one_clear_error(world):
    features, released = world
    table = features.set_index("level").assign(x1=1.0, x2=2.0)
    with pytest.raises(SbiChurnError, match="no feature varies on the 24 released levels"):
        ReleasedDesign().fit(table, released.set_index("level").index)


def test_baseline_and_bayesian_see_the_same_design(world):
    features, released = world
    saturated = _with_saturating_feature(features)
    with pytest.warns(UninformativeFeatureWarning):
        baseline = BaselinePredictor().fit(saturated, released)
    plain = BaselinePredictor().fit(features, released)
    np.testing.assert_allclose(
        baseline.predict(saturated)["pass_rate"], plain.predict(features)["pass_rate"]
    )
    assert baseline.design_.kept_names_ == ["x1", "x2"]


def test_extrapolated_new_levels_are_flagged_with_the_feature_name(world):
    features, released = world
    far = features.copy()
    x1 = features.loc[features.level <= N_RELEASED, "x1"]
    far.loc[far.level == N_LEVELS, "x1"] = x1.max() + 0.5 * (x1.max() - x1.min())
    table = BaselinePredictor().fit(far, released).predict(far)
    assert table.loc[N_LEVELS, "extrapolated"] == "x1"
    assert (table.loc[:N_RELEASED, "extrapolated"] == "").all()


def test_a_saturating_feature_does_not_widen_the_new_levels_intervals(world):
    """The fit with the saturating feature is the fit without it: same design, same draws."""
    features, released = world
    with pytest.warns(UninformativeFeatureWarning, match="best_run"):
        with_it = _small().fit(_with_saturating_feature(features), released)
    without = _small().fit(features, released)
    new = slice(N_RELEASED + 1, N_LEVELS)
    a = with_it.predict(_with_saturating_feature(features)).loc[new]
    b = without.predict(features).loc[new]
    width_a = a.churn_rate_hi - a.churn_rate_lo
    width_b = b.churn_rate_hi - b.churn_rate_lo
    assert np.all(width_a <= 2 * width_b)
    np.testing.assert_allclose(a.churn_rate, b.churn_rate, rtol=1e-6)
    assert with_it.coefficient_names_ == ["x1", "x2"]


def test_a_chain_whose_step_size_collapsed_is_named_and_rerun(world, monkeypatch):
    import numpyro.infer.hmc

    features, released = world
    real_hmc = numpyro.infer.hmc.hmc
    built = []

    def hmc(*args, **kwargs):
        # The first sampler gets a step size so small that no draw moves (float32 positions
        # cannot change by 1e-30): exactly what a collapsed warm-up leaves behind.
        init_kernel, sample_kernel = real_hmc(*args, **kwargs)
        collapsed = not built
        built.append(kwargs)

        def init(*init_args, **init_kwargs):
            if collapsed:
                init_kwargs.update(step_size=1e-30, adapt_step_size=False)
            return init_kernel(*init_args, **init_kwargs)

        return init, sample_kernel

    monkeypatch.setattr(numpyro.infer.hmc, "hmc", hmc)
    with pytest.warns(StuckChainWarning, match=r"chains 0, 1 of 0-1 did not move"):
        # In this process: worker processes ("auto") would build their own, unpatched NUTS.
        model = _small(num_warmup=60, num_samples=60, chain_method="sequential").fit(
            features, released
        )
    assert len(built) == 3  # the first run and one rerun per stuck chain
    assert model.rerun_chains_ == [0, 1]
    assert model.stuck_chains_ == []
    assert np.all(model.draws_["skill_sd"].std(axis=1) > 0)


def test_diagnose_names_a_chain_that_did_not_move():
    rng = np.random.default_rng(0)
    draws = {"mu": rng.normal(size=(4, 50)), "sigma": rng.gamma(2.0, size=(4, 50, 3))}
    draws["mu"][2] = 0.3
    draws["sigma"][2] = 1.5
    assert stuck_chains(draws) == [2]
    report = diagnose(azc.from_draws(draws))
    assert report.stuck_chains == [2]
    assert any(w.startswith("Chain 2 of 0-3 did not move") for w in report.warnings)


def test_the_report_names_dropped_features_and_extrapolated_levels(world):
    from sbi_churn.reports.posterior import design_notes

    features, released = world
    table = _with_saturating_feature(features)
    x1 = features.loc[features.level <= N_RELEASED, "x1"]
    table.loc[table.level == N_LEVELS, "x1"] = x1.min() - (x1.max() - x1.min())
    with pytest.warns(UninformativeFeatureWarning):
        model = BaselinePredictor().fit(table, released)
    text = "\n".join(design_notes(model, model.predict(table)))
    assert "Left out of the fit: `best_run`" in text
    assert "Extrapolated: 1 level(s)" in text and f"{N_LEVELS} (x1)" in text


def test_the_cli_prints_each_package_warning_once(capsys):
    from sbi_churn.cli import _WarningPrinter

    show = _WarningPrinter()
    for _ in range(2):  # e.g. the Bayesian and the baseline predictor fitting the same design
        show(
            UninformativeFeatureWarning("feature 'x' is left out"),
            UninformativeFeatureWarning,
            "f.py",
            1,
        )
    assert capsys.readouterr().err == "Warning: feature 'x' is left out\n"
