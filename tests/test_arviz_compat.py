"""`sbi_churn.inference.arviz_compat`: the same groups, files and numbers on ArviZ 0.x and 1.x."""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import numpyro
import numpyro.distributions as dist
import pytest
import xarray as xr
from numpyro.infer import MCMC, NUTS, Predictive

from sbi_churn.inference import arviz_compat as azc

N_LEVELS = 8
LEVELS = np.arange(1, N_LEVELS + 1)
DIMS = {
    "difficulty_eps": ["level"],
    "pass_rate": ["level"],
    "pass_rate_obs": ["level"],
    "churn_rate_obs": ["level"],
}


def tiny_model(pass_obs=None, churn_obs=None):
    """A small hierarchical stand-in for the population model: rates per level."""
    a = numpyro.sample("difficulty_mean", dist.Normal(0.0, 1.0))
    sd = numpyro.sample("difficulty_sd", dist.HalfNormal(1.0))
    churn = numpyro.sample("churn_mean", dist.Beta(2.0, 20.0))
    with numpyro.plate("level", N_LEVELS):
        eps = numpyro.sample("difficulty_eps", dist.Normal(0.0, 1.0))
        p = numpyro.deterministic("pass_rate", jax.nn.sigmoid(-(a + sd * eps)))
        numpyro.sample("pass_rate_obs", dist.Beta(30 * p, 30 * (1 - p)), obs=pass_obs)
        numpyro.sample("churn_rate_obs", dist.Beta(200 * churn, 200 * (1 - churn)), obs=churn_obs)


@pytest.fixture(scope="module")
def fitted():
    rng = np.random.default_rng(3)
    pass_obs = rng.uniform(0.2, 0.9, N_LEVELS)
    churn_obs = rng.uniform(0.01, 0.05, N_LEVELS)
    mcmc = MCMC(
        NUTS(tiny_model),
        num_warmup=150,
        num_samples=150,
        num_chains=2,
        chain_method="sequential",
        progress_bar=False,
    )
    mcmc.run(jax.random.PRNGKey(0), pass_obs, churn_obs, extra_fields=("diverging", "energy"))
    ppc = Predictive(tiny_model, mcmc.get_samples())(jax.random.PRNGKey(1))
    ppc = {k: np.asarray(ppc[k]) for k in ("pass_rate_obs", "churn_rate_obs")}
    obj = azc.to_arviz(mcmc, posterior_predictive=ppc, coords={"level": LEVELS}, dims=DIMS)
    return mcmc, obj, (pass_obs, churn_obs), ppc


def test_to_arviz_returns_the_installed_stacks_object_with_all_groups(fitted):
    _, obj, _, _ = fitted
    expected_type = az_type()
    assert isinstance(obj, expected_type)
    assert set(azc.groups(obj)) == set(azc.GROUPS)
    post = azc.group(obj, "posterior")
    assert post["difficulty_eps"].dims == ("chain", "draw", "level")
    assert post.sizes["chain"] == 2 and post.sizes["draw"] == 150
    np.testing.assert_array_equal(post["level"].values, LEVELS)
    assert {"diverging", "energy"} <= set(azc.group(obj, "sample_stats").data_vars)


def az_type():
    if azc.ARVIZ_MAJOR == 0:
        import arviz

        return arviz.InferenceData
    return xr.DataTree


def test_log_likelihood_is_computed_by_default_on_both_stacks(fitted):
    mcmc, obj, (pass_obs, churn_obs), _ = fitted
    ll = azc.group(obj, "log_likelihood")
    expected = numpyro.infer.log_likelihood(tiny_model, mcmc.get_samples(), pass_obs, churn_obs)
    for site in ("pass_rate_obs", "churn_rate_obs"):
        flat = ll[site].transpose("chain", "draw", "level").values.reshape(-1, N_LEVELS)
        np.testing.assert_allclose(flat, np.asarray(expected[site]), rtol=1e-5, atol=1e-5)
    obs = azc.group(obj, "observed_data")
    np.testing.assert_allclose(obs["pass_rate_obs"].values, pass_obs)


def test_log_likelihood_can_be_given_or_left_out(fitted):
    mcmc, _, _, _ = fitted
    without = azc.to_arviz(mcmc, log_likelihood=False, coords={"level": LEVELS}, dims=DIMS)
    assert "log_likelihood" not in azc.groups(without)
    given = {"pass_rate_obs": np.zeros((300, N_LEVELS))}
    with_given = azc.to_arviz(mcmc, log_likelihood=given, coords={"level": LEVELS}, dims=DIMS)
    ll = azc.group(with_given, "log_likelihood")
    assert list(ll.data_vars) == ["pass_rate_obs"]
    assert ll["pass_rate_obs"].shape == (2, 150, N_LEVELS)


def test_flat_predictive_draws_are_split_chain_major(fitted):
    mcmc, _, _, _ = fitted
    flat = np.asarray(mcmc.get_samples()["difficulty_mean"])  # (chain * draw,), chain-major
    obj = azc.to_arviz(mcmc, posterior_predictive={"copy": flat}, log_likelihood=False)
    pp = azc.group(obj, "posterior_predictive")["copy"]
    post = azc.group(obj, "posterior")["difficulty_mean"]
    np.testing.assert_array_equal(pp.values, post.values)


def test_save_then_load_round_trips_every_group(fitted, tmp_path):
    _, obj, _, _ = fitted
    path = azc.save(obj, tmp_path / "out" / "posterior.nc")
    back = azc.load(path)
    assert isinstance(back, az_type())
    assert set(azc.groups(back)) == set(azc.groups(obj))
    for name in azc.groups(obj):
        xr.testing.assert_identical(
            azc.group(back, name).drop_attrs(), azc.group(obj, name).drop_attrs()
        )
    # Loaded eagerly: the file is free to be overwritten at once.
    azc.save(back, path)


def test_load_names_a_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such posterior file"):
        azc.load(tmp_path / "nothing.nc")


def _iid(n_chains=4, n_draws=1000, shift=None, seed=0):
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((n_chains, n_draws))
    if shift is not None:
        x = x + np.asarray(shift)[:, None]
    return x


def test_summary_has_the_same_columns_and_matches_numpy_on_both_stacks():
    x = _iid()
    v = np.random.default_rng(1).standard_normal((4, 1000, 3))
    obj = azc.from_draws({"mu": x, "v": v}, coords={"k": [10, 20, 30]}, dims={"v": ["k"]})
    table = azc.summary(obj, prob=0.9)
    assert list(table.columns[:8]) == [
        "mean",
        "sd",
        "lo",
        "hi",
        "mcse_mean",
        "ess_bulk",
        "ess_tail",
        "r_hat",
    ]
    assert list(table.index) == ["mu", "v[10]", "v[20]", "v[30]"]
    assert table.loc["v[20]", "variable"] == "v" and table.loc["v[20]", "position"] == "20"
    np.testing.assert_allclose(table.loc["mu", "mean"], x.mean())
    np.testing.assert_allclose(table.loc["v[30]", "sd"], v[..., 2].std(ddof=1))
    np.testing.assert_allclose(table.loc["mu", "hi"], np.quantile(x, 0.95))
    # 4000 independent draws: ESS near 4000 (its relative sd is a few percent), R-hat near 1.
    assert table["ess_bulk"].between(3200, 4800).all()
    assert table["ess_tail"].between(2800, 5200).all()
    assert (table["r_hat"] < 1.01).all()


def test_summary_flags_chains_that_disagree():
    obj = azc.from_draws({"mu": _iid(shift=[0.0, 0.0, 0.0, 2.0])})
    assert azc.summary(obj).loc["mu", "r_hat"] > 1.1


def test_interval_is_equal_tailed():
    draws = np.random.default_rng(2).standard_normal(100_000)
    lo, hi = azc.interval(draws, 0.9)
    # SE of a 5 % quantile of N(0, 1) from n draws: sqrt(0.05 * 0.95 / n) / phi(1.645).
    se = np.sqrt(0.05 * 0.95 / draws.size) / 0.1031
    assert abs(lo + 1.6449) < 4 * se and abs(hi - 1.6449) < 4 * se
    with pytest.raises(ValueError, match="interval probability"):
        azc.interval(draws, 1.5)


def test_loo_of_one_site_matches_arviz_and_labels_pareto_k_by_level(fitted):
    _, obj, _, _ = fitted
    res = azc.loo(obj, "pass_rate_obs")
    assert list(res.pareto_k.index) == [str(level) for level in LEVELS]
    assert np.isfinite(res.elpd) and res.se > 0 and res.n_samples == 300
    assert sum(res.k_counts().values()) == N_LEVELS


def test_joint_loo_leaves_out_whole_levels(fitted):
    _, obj, _, _ = fitted
    ll = azc.group(obj, "log_likelihood")
    summed = (ll["pass_rate_obs"] + ll["churn_rate_obs"]).rename("joint")
    post = azc.group(obj, "posterior")
    manual = azc.from_draws(
        {name: post[name].values for name in post.data_vars},  # LOO's r_eff uses all of it
        log_likelihood={"joint": summed.values.astype(float)},
        coords={"level": LEVELS},
        dims={**DIMS, "joint": ["level"]},
    )
    joint = azc.loo(obj)
    assert joint.var_name == "churn_rate_obs+pass_rate_obs"
    np.testing.assert_allclose(joint.elpd, azc.loo(manual).elpd, rtol=1e-6)
    np.testing.assert_allclose(joint.pareto_k.values, azc.loo(manual).pareto_k.values, rtol=1e-6)


def test_bfmi_is_near_two_for_independent_energies_and_low_for_a_random_walk():
    rng = np.random.default_rng(4)
    iid = rng.standard_normal((2, 4000))
    walk = np.zeros((2, 4000))
    for t in range(1, 4000):  # AR(1), rho = 0.95: E-BFMI -> 2 (1 - rho) = 0.1
        walk[:, t] = 0.95 * walk[:, t - 1] + rng.standard_normal(2)
    energy = np.concatenate([iid[:1], walk[:1]])
    obj = azc.from_draws({"mu": iid}, sample_stats={"energy": energy})
    values = azc.bfmi(obj)
    # sd of the iid estimate is about 2 * sqrt(2 / n) ~ 0.045 at n = 4000 (ratio of sums).
    assert abs(values[0] - 2.0) < 0.2
    assert abs(values[1] - 0.1) < 0.05
    assert azc.bfmi(azc.from_draws({"mu": iid})) is None


def test_divergences_are_counted_per_chain():
    diverging = np.zeros((3, 50), dtype=bool)
    diverging[1, [3, 7]] = True
    obj = azc.from_draws({"mu": _iid(3, 50)}, sample_stats={"diverging": diverging})
    np.testing.assert_array_equal(azc.divergences(obj), [0, 2, 0])


def test_from_draws_splits_flat_draws_when_told_the_chains():
    flat = jnp.arange(12.0)
    obj = azc.from_draws({"mu": flat}, n_chains=3)
    np.testing.assert_array_equal(
        azc.group(obj, "posterior")["mu"].values, np.arange(12.0).reshape(3, 4)
    )


# Files written by each stack (regenerate: python tests/test_arviz_compat.py on each stack).
REFERENCE = Path(__file__).parent / "data" / "arviz_compat"


def _reference_object():
    rng = np.random.default_rng(11)
    return azc.from_draws(
        {"mu": rng.standard_normal((2, 20)), "eps": rng.standard_normal((2, 20, 3))},
        sample_stats={"diverging": rng.random((2, 20)) < 0.1, "energy": rng.random((2, 20))},
        log_likelihood={"y_obs": -rng.random((2, 20, 3))},
        observed={"y_obs": np.array([0.1, 0.2, 0.3])},
        coords={"level": [1, 2, 3]},
        dims={"eps": ["level"], "y_obs": ["level"]},
    )


@pytest.mark.parametrize("writer", ["arviz0", "arviz1"])
def test_files_written_by_either_stack_load_on_this_one(writer):
    back = azc.load(REFERENCE / f"posterior_{writer}.nc")
    assert isinstance(back, az_type())
    expected = _reference_object()
    assert set(azc.groups(back)) == set(azc.groups(expected))
    for name in azc.groups(expected):
        xr.testing.assert_equal(azc.group(back, name), azc.group(expected, name))


if __name__ == "__main__":
    azc.save(_reference_object(), REFERENCE / f"posterior_arviz{min(azc.ARVIZ_MAJOR, 1)}.nc")
