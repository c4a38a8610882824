"""How the Bayesian predictor runs NUTS here: JAX's compiled code reclaimed near the memory-map
limit."""

from __future__ import annotations


def test_compiled_code_is_reclaimed_only_near_the_memory_map_limit(monkeypatch):
    # The guard against LLVM running out of memory maps after a few dozen fits: it clears
    # JAX's caches above the given share of vm.max_map_count, and only there.
    import builtins
    import io

    import jax

    from sbi_churn.predictors.nuts import reclaim_compiled_code

    cleared = []
    monkeypatch.setattr(jax, "clear_caches", lambda: cleared.append(True))
    real_open = builtins.open

    def fake_proc(limit: int, maps: int):
        def fake_open(path, *args, **kwargs):
            if path == "/proc/sys/vm/max_map_count":
                return io.BytesIO(f"{limit}\n".encode())
            if path == "/proc/self/maps":
                return io.BytesIO(b"m\n" * maps)
            return real_open(path, *args, **kwargs)

        return fake_open

    monkeypatch.setattr(builtins, "open", fake_proc(1000, 400))
    assert reclaim_compiled_code(0.5) is False and not cleared
    monkeypatch.setattr(builtins, "open", fake_proc(1000, 600))
    assert reclaim_compiled_code(0.5) is True and cleared == [True]

    def no_proc(path, *args, **kwargs):  # another platform: no /proc
        if str(path).startswith("/proc/"):
            raise FileNotFoundError(path)
        return real_open(path, *args, **kwargs)

    monkeypatch.setattr(builtins, "open", no_proc)
    assert reclaim_compiled_code(0.0) is False and cleared == [True]


def test_auto_chain_method_spreads_chains_over_the_cores_and_runs_one_alone(monkeypatch):
    from sbi_churn.predictors import nuts

    monkeypatch.setattr(nuts, "usable_cores", lambda: [0, 1])
    assert nuts.choose_chain_method(4) == "processes"
    assert nuts.choose_chain_method(1) == "sequential"
    assert nuts.choose_chain_method(4, "vectorized") == "vectorized"
    monkeypatch.setattr(nuts, "usable_cores", lambda: [0])
    assert nuts.choose_chain_method(4) == "sequential"


def test_chains_in_worker_processes_are_the_chains_run_here():
    # Chain i depends on its key and start alone, not on the process or the worker count.
    import jax
    import numpy as np

    from sbi_churn.predictors.nuts import run_chains_in_processes, sample_chains

    keys = jax.random.split(jax.random.PRNGKey(3), 3)
    starts = {"mu": np.array([1.0, 2.0, 3.0]), "log_s": np.zeros(3), "tau": np.zeros((3, 2))}
    draws, stats = run_chains_in_processes(_SAMPLER, keys, {"y": 2.0}, starts)
    assert draws["mu"].shape == (3, 15) and stats["num_steps"].shape == (3, 15)
    assert set(stats) == {"diverging", "num_steps", "energy"}
    for i in range(3):
        start = {k: v[i : i + 1] for k, v in starts.items()}
        here, _ = sample_chains(_SAMPLER, keys[i : i + 1], {"y": 2.0}, start)
        np.testing.assert_allclose(draws["mu"][i], here["mu"][0], rtol=1e-5)


def test_the_compiled_chains_sample_the_posterior_with_its_deterministic_sites():
    # NumPyro's NUTS kernels in one program per process: the draws are the model's posterior
    # (mu ~ N(2, 0.1^2) to within Monte-Carlo error), constrained (tau > 0), with the
    # deterministic sites NumPyro's MCMC.get_samples would return.
    import jax
    import numpy as np

    from sbi_churn.predictors.nuts import sample_chains

    settings = {**_SAMPLER, "warmup": 200, "draws": 400}
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    starts = {"mu": np.array([0.0, 4.0]), "log_s": np.zeros(2), "tau": np.zeros((2, 2))}
    draws, stats = sample_chains(settings, keys, {"y": 2.0}, starts)
    mu = draws["mu"].ravel()
    assert abs(mu.mean() - 2.0) < 4 * 0.1 / np.sqrt(len(mu) / 4)  # ESS >= a quarter
    assert 0.08 < mu.std() < 0.12
    assert np.all(draws["tau"] > 0) and draws["tau"].shape == (2, 400, 2)
    np.testing.assert_allclose(draws["mu_twice"], 2 * draws["mu"], rtol=1e-6)
    assert not stats["diverging"].any()


def _gaussian_model(y=None):
    import numpyro
    import numpyro.distributions as dist

    mu = numpyro.sample("mu", dist.Normal(0.0, 10.0))
    log_s = numpyro.sample("log_s", dist.Normal(0.0, 1.0))
    tau = numpyro.sample("tau", dist.LogNormal(0.0, 1.0).expand([2]).to_event(1))
    numpyro.sample("y", dist.Normal(mu, 0.1), obs=y)
    numpyro.sample("z", dist.Normal(log_s, 0.5), obs=0.3)
    numpyro.deterministic("mu_twice", 2 * mu)
    del tau


_SAMPLER = dict(
    model=_gaussian_model,
    warmup=40,
    draws=15,
    dense_mass=False,
    target_accept=0.8,
    max_tree_depth=5,
    progress_bar=False,
)


def test_mode_start_finds_the_mode_and_its_laplace_variances():
    import numpy as np

    from sbi_churn.predictors.nuts_start import mode_start

    start = mode_start(_gaussian_model, {"y": 2.0}, seed=0, dense_blocks=False)
    mode = start.by_site(start.mode)
    variance = start.by_site(start.variance)
    # mu: posterior N(2 * 100 / (100 + 0.01) ...) ~ N(2.0, 0.1^2); log_s: precision 1 + 4.
    np.testing.assert_allclose(mode["mu"], 2.0, atol=1e-3)
    np.testing.assert_allclose(variance["mu"], 0.01, rtol=0.02)
    np.testing.assert_allclose(mode["log_s"], 0.3 * 4 / 5, atol=1e-3)
    np.testing.assert_allclose(variance["log_s"], 1 / 5, rtol=0.02)
    # tau (log scale, unconstrained) has curvature 1 of its own: kept at unit scale.
    np.testing.assert_allclose(variance["tau"], [1.0, 1.0], rtol=0.02)
    assert start.converged and start.inverse_mass.shape == (4,)
    starts = start.starts(3, seed=1)
    assert starts["tau"].shape == (3, 2) and starts["mu"].shape == (3,)
    assert not np.allclose(starts["mu"][0], starts["mu"][1])
    assert start.starts(1, seed=1)["tau"].shape == (2,)


def test_mode_start_gives_the_mass_blocks_numpyro_asks_for():
    from sbi_churn.predictors.nuts_start import mode_start

    start = mode_start(_gaussian_model, {"y": 2.0}, seed=0, dense_blocks=[("mu", "tau")])
    assert set(start.inverse_mass) == {("mu", "tau"), ("log_s",)}
    assert start.inverse_mass[("mu", "tau")].shape == (3, 3)
    assert start.inverse_mass[("log_s",)].shape == (1,)


def _correlated_model():
    import numpyro
    import numpyro.distributions as dist

    a = numpyro.sample("a", dist.Normal(0.0, 10.0))
    b = numpyro.sample("b", dist.Normal(0.0, 10.0))
    c = numpyro.sample("c", dist.Normal(0.0, 1.0))
    numpyro.sample("sum", dist.Normal(a + b, 0.1), obs=1.0)
    numpyro.sample("diff", dist.Normal(a - 0.5 * b, 0.2), obs=0.0)
    numpyro.sample("alone", dist.Normal(c, 0.5), obs=0.2)


def test_a_dense_block_starts_from_the_laplace_covariance():
    # A Gaussian posterior: its Laplace covariance is exact, inv(A^T S^-1 A + prior precision)
    # over (a, b), strongly correlated; c, outside the block, keeps its variance alone.
    import numpy as np

    from sbi_churn.predictors.nuts_start import mode_start

    start = mode_start(_correlated_model, {}, seed=0, dense_blocks=[("a", "b")])
    design = np.array([[1.0, 1.0], [1.0, -0.5]])
    precision = design.T @ np.diag([1 / 0.1**2, 1 / 0.2**2]) @ design + np.eye(2) / 100
    expected = np.linalg.inv(precision)
    block = np.asarray(start.inverse_mass[("a", "b")])
    np.testing.assert_allclose(block, expected, rtol=0.05, atol=2e-5)
    np.testing.assert_allclose(start.inverse_mass[("c",)], [1 / (1 + 4)], rtol=0.02)
    # The starts spread like that covariance: a and b move against each other.
    starts = start.starts(400, seed=2)
    spread = np.cov(np.stack([starts["a"], starts["b"]]))
    assert spread[0, 1] / np.sqrt(spread[0, 0] * spread[1, 1]) < -0.5
    diagonal = mode_start(_correlated_model, {}, seed=0, dense_blocks=False)
    assert np.count_nonzero(diagonal.covariance - np.diag(np.diag(diagonal.covariance))) == 0
