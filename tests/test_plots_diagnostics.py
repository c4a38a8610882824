"""Posterior plots draw from ArviZ objects and tables on both stacks."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sbi_churn.inference import arviz_compat as azc
from sbi_churn.plots.diagnostics import plot_ppc_levels, plot_retention, plot_trace_rank

N_CHAINS, N_DRAWS, N_LEVELS = 3, 200, 10
LEVELS = np.arange(1, N_LEVELS + 1)
OBSERVED = np.array([2, 3, 5, 8])


@pytest.fixture(scope="module")
def posterior():
    rng = np.random.default_rng(0)
    rate = 1 / (1 + np.exp(-np.linspace(-1, 1, N_LEVELS)))
    pass_draws = np.clip(rate + 0.05 * rng.standard_normal((N_CHAINS, N_DRAWS, N_LEVELS)), 0, 1)
    observed = rate[OBSERVED - 1].copy()
    observed[-1] = 0.99  # far outside its band
    return azc.from_draws(
        {
            "mu": rng.standard_normal((N_CHAINS, N_DRAWS)),
            "coef": rng.standard_normal((N_CHAINS, N_DRAWS, 2)),
            "eps": rng.standard_normal((N_CHAINS, N_DRAWS, N_LEVELS)),
        },
        posterior_predictive={
            "pass_rate": pass_draws,
            "pass_rate_obs": pass_draws[..., OBSERVED - 1],
        },
        observed={"pass_rate_obs": observed},
        coords={"level": LEVELS, "observed_level": OBSERVED, "feature": ["a", "b"]},
        dims={
            "coef": ["feature"],
            "eps": ["level"],
            "pass_rate": ["level"],
            "pass_rate_obs": ["observed_level"],
        },
    )


def test_trace_rank_has_one_row_per_scalar_entry_and_writes_a_png(posterior, tmp_path):
    fig = plot_trace_rank(posterior, ["mu", "coef"], path=tmp_path / "trace.png")
    axes = fig.get_axes()
    assert len(axes) == 2 * 3  # mu, coef[a], coef[b]; trace and rank each
    assert axes[2].get_ylabel() == "coef[a]"
    assert len(axes[0].get_lines()) == N_CHAINS
    assert (tmp_path / "trace.png").stat().st_size > 1000


def test_trace_rank_default_skips_per_level_vectors_longer_than_sixteen(posterior):
    rng = np.random.default_rng(1)
    obj = azc.from_draws(
        {"mu": rng.standard_normal((2, 50)), "long": rng.standard_normal((2, 50, 17))}
    )
    assert len(plot_trace_rank(obj).get_axes()) == 2


def test_ppc_bands_mark_observations_outside_the_widest_band(posterior, tmp_path):
    fig = plot_ppc_levels(
        posterior, pairs=[("pass_rate", "pass_rate_obs")], path=tmp_path / "ppc.png"
    )
    (ax,) = fig.get_axes()
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "outside 90% (1 of 4)" in labels
    red = [c for c in ax.collections if c.get_label().startswith("outside")]
    np.testing.assert_array_equal(red[0].get_offsets()[:, 0], [8])
    assert (tmp_path / "ppc.png").is_file()


def test_retention_plot_needs_its_band_columns(tmp_path):
    levels = pd.Index(LEVELS, name="level")
    curve = np.cumprod(np.full(N_LEVELS, 0.97))
    table = pd.DataFrame(
        {"retention": curve, "retention_lo": curve - 0.02, "retention_hi": curve + 0.02},
        index=levels,
    )
    fig = plot_retention(table, path=tmp_path / "retention.png")
    assert fig.get_axes()[0].get_ylabel().startswith("share of starting players")
    with pytest.raises(KeyError, match="retention_lo"):
        plot_retention(table.drop(columns="retention_lo"))
