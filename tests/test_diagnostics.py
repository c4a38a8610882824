"""`diagnose` passes healthy posteriors and names each pathology in plain words."""

from __future__ import annotations

import numpy as np
import pytest

from sbi_churn.inference import arviz_compat as azc
from sbi_churn.inference.diagnostics import THRESHOLDS, diagnose

N_CHAINS, N_DRAWS, N_LEVELS = 4, 1000, 6
LEVELS = np.arange(1, N_LEVELS + 1)


def _posterior(seed=0, **overrides):
    """4 x 1000 independent draws of a scalar and a per-level vector, plus sampler stats."""
    rng = np.random.default_rng(seed)
    posterior = {
        "mu": rng.standard_normal((N_CHAINS, N_DRAWS)),
        "eps": rng.standard_normal((N_CHAINS, N_DRAWS, N_LEVELS)),
    }
    stats = {
        "diverging": np.zeros((N_CHAINS, N_DRAWS), dtype=bool),
        "energy": rng.standard_normal((N_CHAINS, N_DRAWS)),
    }
    # A well-behaved pointwise log-likelihood: small, smooth variation across draws.
    ll = -1.0 + 0.05 * rng.standard_normal((N_CHAINS, N_DRAWS, N_LEVELS))
    parts = {"posterior": posterior, "sample_stats": stats, "log_likelihood": {"y_obs": ll}}
    for key, value in overrides.items():
        group, name = key.split("__")
        parts[group][name] = value
    return azc.from_draws(
        parts["posterior"],
        sample_stats=parts["sample_stats"],
        log_likelihood=parts["log_likelihood"],
        coords={"level": LEVELS},
        dims={"eps": ["level"], "y_obs": ["level"]},
    )


def test_healthy_posterior_passes_every_check():
    report = diagnose(_posterior())
    assert report.ok, report.warnings
    assert report.n_chains == N_CHAINS and report.n_draws == N_DRAWS
    assert list(report.parameters.index[:2]) == ["mu", "eps[1]"]
    assert report.divergences.tolist() == [0] * N_CHAINS
    assert report.bfmi.shape == (N_CHAINS,)
    assert set(report.loo) == {"y_obs"}
    assert "All checks passed" in report.to_markdown()


def test_chains_that_disagree_give_an_r_hat_warning_naming_the_entry():
    eps = np.random.default_rng(1).standard_normal((N_CHAINS, N_DRAWS, N_LEVELS))
    eps[0, :, 2] += 1.5  # chain 0 sits elsewhere for level 3
    report = diagnose(_posterior(posterior__eps=eps))
    (message,) = [w for w in report.warnings if w.startswith("R-hat")]
    assert "eps (1 entry, worst eps[3]" in message
    assert "warm-up" in message and "not converged" in message


def test_sticky_chains_give_low_bulk_and_tail_ess_warnings():
    rng = np.random.default_rng(2)
    walk = np.zeros((N_CHAINS, N_DRAWS))
    for t in range(1, N_DRAWS):  # AR(1) with rho = 0.99: ESS ~ n (1 - rho) / (1 + rho) ~ 20
        walk[:, t] = 0.99 * walk[:, t - 1] + 0.1 * rng.standard_normal(N_CHAINS)
    report = diagnose(_posterior(posterior__mu=walk))
    text = " ".join(report.warnings)
    assert "Bulk ESS is below 400 for mu" in text
    assert "Tail ESS is below 400 for mu" in text
    assert report.parameters.loc["mu", "ess_bulk"] < THRESHOLDS["ess_bulk"]


def test_divergences_are_counted_and_explained():
    diverging = np.zeros((N_CHAINS, N_DRAWS), dtype=bool)
    diverging[2, :5] = True
    report = diagnose(_posterior(sample_stats__diverging=diverging))
    (message,) = [w for w in report.warnings if "divergent" in w]
    assert message.startswith("5 divergent transitions")
    assert "[0, 0, 5, 0]" in message and "target_accept" in message


def test_low_bfmi_is_reported_per_chain():
    rng = np.random.default_rng(3)
    energy = rng.standard_normal((N_CHAINS, N_DRAWS))
    slow = np.zeros(N_DRAWS)
    for t in range(1, N_DRAWS):  # E-BFMI of an AR(1) with rho = 0.95 is about 0.1
        slow[t] = 0.95 * slow[t - 1] + rng.standard_normal()
    energy[1] = slow
    report = diagnose(_posterior(sample_stats__energy=energy))
    (message,) = [w for w in report.warnings if w.startswith("E-BFMI")]
    assert "chain 1:" in message and "chain 0" not in message
    assert "Reparameterise" in message


def test_missing_energy_is_reported_as_not_recorded_not_as_a_failure():
    obj = azc.from_draws(
        {"mu": np.random.default_rng(4).standard_normal((N_CHAINS, N_DRAWS))},
        sample_stats={"diverging": np.zeros((N_CHAINS, N_DRAWS), dtype=bool)},
    )
    report = diagnose(obj)
    assert report.bfmi is None and report.ok
    assert "not recorded" in report.to_markdown()
    assert any("extra_fields=('diverging', 'energy')" in n for n in report.notes)


def test_too_few_draws_for_psis_loo_skip_it_with_a_note_on_both_stacks():
    rng = np.random.default_rng(5)
    obj = azc.from_draws(
        {"mu": rng.standard_normal((1, 20))},
        log_likelihood={"y_obs": -1.0 + 0.05 * rng.standard_normal((1, 20, N_LEVELS))},
    )
    report = diagnose(obj)
    assert report.loo == {}
    assert any("PSIS-LOO: skipped, 20 posterior draws are too few" in n for n in report.notes)


def test_an_influential_level_gives_a_pareto_k_warning_naming_it():
    rng = np.random.default_rng(5)
    ll = -1.0 + 0.05 * rng.standard_normal((N_CHAINS, N_DRAWS, N_LEVELS))
    # Level 4's log-likelihood has a heavy left tail across draws, so its importance ratios
    # 1 / p(y_4 | theta) have a heavy right tail: a few draws dominate leaving it out.
    ll[..., 3] = -1.0 - 3.0 * rng.standard_exponential((N_CHAINS, N_DRAWS)) ** 2
    report = diagnose(_posterior(log_likelihood__y_obs=ll))
    k = report.loo["y_obs"].pareto_k
    assert k["4"] > THRESHOLDS["pareto_k"]
    (message,) = [w for w in report.warnings if "Pareto-k" in w]
    assert "(levels 4)" in message and "Check the flagged levels" in message
    assert "K-fold cross-validation over levels" not in message  # one level is not many


def test_many_influential_levels_point_to_k_fold_cross_validation():
    rng = np.random.default_rng(7)
    ll = -1.0 + 0.05 * rng.standard_normal((N_CHAINS, N_DRAWS, N_LEVELS))
    ll[..., :5] = -1.0 - 3.0 * rng.standard_exponential((N_CHAINS, N_DRAWS, 5)) ** 2
    report = diagnose(_posterior(log_likelihood__y_obs=ll))
    assert (report.loo["y_obs"].pareto_k > THRESHOLDS["pareto_k"]).sum() >= 3
    (message,) = [w for w in report.warnings if "Pareto-k" in w]
    assert "K-fold cross-validation over levels (`sbi-churn evaluate`)" in message


def test_two_observed_sites_get_a_joint_whole_level_loo():
    rng = np.random.default_rng(6)
    obj = azc.from_draws(
        {"mu": rng.standard_normal((N_CHAINS, N_DRAWS))},
        log_likelihood={
            "pass_rate_obs": -1 + 0.05 * rng.standard_normal((N_CHAINS, N_DRAWS, N_LEVELS)),
            "churn_rate_obs": -2 + 0.05 * rng.standard_normal((N_CHAINS, N_DRAWS, N_LEVELS)),
        },
        coords={"level": LEVELS},
        dims={"pass_rate_obs": ["level"], "churn_rate_obs": ["level"]},
    )
    report = diagnose(obj)
    assert set(report.loo) == {"pass_rate_obs", "churn_rate_obs", "churn_rate_obs+pass_rate_obs"}
    joint = report.loo["churn_rate_obs+pass_rate_obs"]
    # Nearly constant log-likelihoods: elpd is close to the sum of the per-level means.
    assert joint.elpd == pytest.approx(-3.0 * N_LEVELS, abs=0.1)


def test_markdown_lists_warnings_sampler_and_parameters():
    diverging = np.zeros((N_CHAINS, N_DRAWS), dtype=bool)
    diverging[0, 0] = True
    text = diagnose(_posterior(sample_stats__diverging=diverging)).to_markdown()
    assert "**1 check(s) failed:**" in text
    assert "| 0 | 1 |" in text  # chain 0: one divergence
    assert "## PSIS-LOO" in text and "## Scalar parameters" in text
    assert "| mu |" in text and "| eps | 6 |" in text


def test_chains_in_different_places_make_the_intervals_not_usable_in_words():
    from sbi_churn.reports.html import convergence_verdict

    mu = np.random.default_rng(1).standard_normal((N_CHAINS, N_DRAWS))
    mu[2] += 3.0  # one chain found another answer
    report = diagnose(_posterior(posterior__mu=mu))
    words = report.disagreement()
    assert words is not None and "mu (" in words and "not usable" in words
    assert convergence_verdict(report)["verdict"].startswith("Not usable.")
    mild = np.random.default_rng(1).standard_normal((N_CHAINS, N_DRAWS))
    mild[2] += 0.35  # R-hat just over 1.01: more draws, not a different answer
    report = diagnose(_posterior(posterior__mu=mild))
    assert not report.ok and report.disagreement() is None
    assert diagnose(_posterior()).disagreement() is None


def test_a_report_of_disagreeing_chains_says_so_before_anything_else(tmp_path):
    from sbi_churn.reports.posterior import write_report

    mu = np.random.default_rng(1).standard_normal((N_CHAINS, N_DRAWS))
    mu[0] -= 3.0
    report = diagnose(_posterior(posterior__mu=mu))
    text = write_report(tmp_path, title="t", lines=[], files={}, report=report).read_text()
    assert "**Diagnostics: The chains disagree (R-hat above 1.1 for mu" in text
