"""NUTS for the population model: the sampler, how its chains run here, stuck-chain reruns.

:func:`sample_chains` runs NUTS chains one after another in one compiled program (NumPyro's
NUTS kernels and adaptation), :func:`run_chains_in_processes` runs them in worker processes,
one a core, each by :func:`sample_chains`; :func:`nuts_sampler` builds NumPyro's ``MCMC`` of
NUTS with the same settings (mass matrix structure, target acceptance, tree depth) for
NumPyro's own chain methods, which :func:`run_chains` runs; :func:`rerun_stuck_chains`
samples again, once, each chain that never moved. :func:`choose_chain_method` picks how the
chains share this machine's cores and :func:`reclaim_compiled_code` keeps a process that fits
many models below Linux's memory-map limit.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np

from ..tables.errors import SbiChurnError, SbiChurnWarning

__all__ = [
    "EXTRA_FIELDS",
    "ChainWorker",
    "StuckChainWarning",
    "choose_chain_method",
    "mass_structure",
    "nuts_sampler",
    "reclaim_compiled_code",
    "rerun_stuck_chains",
    "run_chains",
    "run_chains_in_processes",
    "sample_chains",
    "usable_cores",
]

#: Sampler statistics kept per draw; energy gives the E-BFMI.
EXTRA_FIELDS = ("diverging", "num_steps", "energy")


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


def usable_cores() -> list[int]:
    """The CPU cores this process may run on."""
    try:
        return sorted(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return list(range(os.cpu_count() or 1))


def choose_chain_method(num_chains: int, requested: str = "auto") -> str:
    """How to run ``num_chains`` NUTS chains: ``requested``, or for ``"auto"`` several chains
    on a machine of several cores ``"processes"`` (:func:`run_chains_in_processes`), else
    ``"sequential"`` (:func:`sample_chains` in this process). NumPyro's own ``"vectorized"``
    and ``"parallel"`` run its ``MCMC`` in this process.

    Why not NumPyro's: on CPU a batched (``"vectorized"``) step costs about what its chains'
    gradients cost one after another and waits for the chain with the longest trajectory, and
    ``"parallel"`` (one XLA host device a chain) grows memory through the warm-up
    (measurements in ``docs/concepts/predictors.md``).
    """
    if requested != "auto":
        return requested
    return "processes" if num_chains > 1 and len(usable_cores()) > 1 else "sequential"


class ChainWorker:
    """One worker process of :func:`run_chains_in_processes`: its chains, one after another
    (:func:`sample_chains`), on one core.

    ``core`` pins the process (before JAX starts its thread pool); ``sampler`` holds the
    keyword arguments of :func:`nuts_sampler` but ``chains`` and ``chain_method``.
    """

    def __init__(self, core: int | None, sampler: dict) -> None:
        if core is not None and hasattr(os, "sched_setaffinity"):
            os.sched_setaffinity(0, {core})
        self.sampler = sampler

    def run(self, keys: np.ndarray, model_kwargs: dict, init_params: dict):
        """:func:`sample_chains` of ``len(keys)`` chains, chain ``i`` from ``keys[i]`` and
        ``init_params`` entry ``i`` (a leading chain axis)."""
        return sample_chains(self.sampler, keys, model_kwargs, init_params)


def run_chains_in_processes(
    sampler: dict, keys: Any, model_kwargs: dict, init_params: dict
) -> tuple[dict, dict]:
    """Chains in worker processes, one a core: ``(draws, statistics)`` as :func:`sample_chains`.

    Chain ``i`` runs from ``keys[i]`` (``jax.random.split`` of the fit's key, as NumPyro splits
    it for its own multi-chain methods) and ``init_params`` entry ``i``; the chains are split
    into as many contiguous groups as there are usable cores (at most one a chain), each group
    sampled in its own :class:`~sbi_churn.parallel.WorkerGroup` process pinned to one core,
    its chains one after another by :func:`sample_chains`. A chain's draws depend on its key
    and start only, not on how many workers share the chains. ``sampler``: keyword arguments
    of :func:`nuts_sampler` but ``chains`` and ``chain_method``.
    """
    import jax

    from ..parallel import WorkerGroup

    keys = np.asarray(keys)
    cores = usable_cores()
    groups = np.array_split(np.arange(len(keys)), min(len(keys), len(cores)))
    sampler = {**sampler, "inverse_mass": jax.tree.map(np.asarray, sampler.get("inverse_mass"))}
    init = jax.tree.map(np.asarray, dict(init_params))
    calls = [(keys[g], model_kwargs, {k: v[g] for k, v in init.items()}) for g in groups]
    with WorkerGroup(ChainWorker, [(cores[i], sampler) for i in range(len(groups))]) as group:
        results = group.call("run", calls)
    draws, stats = (
        {k: np.concatenate([r[part][k] for r in results]) for k in results[0][part]}
        for part in (0, 1)
    )
    return draws, stats


def sample_chains(
    sampler: dict, keys: Any, model_kwargs: dict, init_params: dict
) -> tuple[dict, dict]:
    """NUTS chains in this process, one after another, by one compiled program:
    ``(draws, statistics)``, numpy arrays ``(n_chains, n_draws, ...)``.

    Chain ``i`` starts from ``init_params`` entry ``i`` (unconstrained, by site, a leading
    chain axis) with key ``keys[i]``. The program is NumPyro's NUTS kernels
    (:func:`numpyro.infer.hmc.hmc` on the model's potential energy, with NumPyro's step-size
    and mass-matrix adaptation) run through the warm-up and the draws in ``lax.scan``, the
    kept draws constrained with the model's deterministic sites (what
    ``MCMC.get_samples`` returns); the statistics are those of :data:`EXTRA_FIELDS`. It is
    compiled once and reused by every chain: NumPyro's ``MCMC`` initialises each chain by
    running the model op by op and compiles its sampling loop again for each one, 15-25 s a
    chain on the population model (``docs/concepts/predictors.md``). ``sampler``: keyword
    arguments of :func:`nuts_sampler` but ``chains`` and ``chain_method``.
    """
    import jax.numpy as jnp

    keys = np.asarray(keys)
    settings = dict(sampler)
    inverse_mass = settings.pop("inverse_mass", None)  # an argument of the compiled program
    run = _chain_program(model_kwargs=model_kwargs, **settings)
    results = []
    for i, key in enumerate(keys):
        start = {k: jnp.asarray(v[i]) for k, v in init_params.items()}
        results.append(run(jnp.asarray(key), start, inverse_mass))
    return tuple(  # type: ignore[return-value]
        to_host({k: jnp.stack([r[part][k] for r in results]) for k in results[0][part]})
        for part in ("draws", "statistics")
    )


def _chain_program(
    model: Callable,
    *,
    model_kwargs: dict,
    warmup: int,
    draws: int,
    dense_mass: bool | str,
    target_accept: float,
    max_tree_depth: int,
    progress_bar: bool,
) -> Callable:
    """``run(key, start, inverse_mass) -> {"draws", "statistics"}``, one chain, jitted
    (:func:`sample_chains`); the inverse mass is an argument, so one compilation serves any
    start (None starts from the identity)."""
    from functools import partial

    import jax
    from numpyro.infer.hmc import hmc
    from numpyro.infer.util import constrain_fn, potential_energy

    init_kernel, sample_kernel = hmc(
        potential_fn=partial(potential_energy, model, (), model_kwargs), algo="NUTS"
    )
    structure = mass_structure(dense_mass)
    report = _progress_reporter(warmup + draws) if progress_bar else None

    def step(state, i):
        state = sample_kernel(state)
        if report is not None:
            jax.debug.callback(report, i)
        return state, (state.z, state.diverging, state.num_steps, state.energy)

    @jax.jit
    def run(key, start, inverse_mass):
        state = init_kernel(
            start,
            warmup,
            inverse_mass_matrix=inverse_mass,
            dense_mass=structure,
            target_accept_prob=target_accept,
            max_tree_depth=max_tree_depth,
            rng_key=key,
        )
        # One scan through warm-up and draws (the warm-up's few positions are dropped after):
        # a second scan would compile NUTS's step a second time.
        _, trace = jax.lax.scan(step, state, jax.numpy.arange(warmup + draws))
        z, diverging, num_steps, energy = jax.tree.map(lambda x: x[warmup:], trace)
        kept = jax.lax.map(
            lambda one: constrain_fn(model, (), model_kwargs, one, return_deterministic=True), z
        )
        statistics = {"diverging": diverging, "num_steps": num_steps, "energy": energy}
        return {"draws": kept, "statistics": statistics}

    return run


def _progress_reporter(total: int) -> Callable:
    """A host callback ``report(i)`` that moves a progress bar of ``total`` iterations."""
    from tqdm.auto import tqdm

    bar = tqdm(total=total, desc="NUTS", unit="it", leave=False)

    def report(i) -> None:
        bar.n = int(i) + 1
        if bar.n % 10 == 0 or bar.n == total:
            bar.refresh()
        if bar.n == total:
            bar.reset()

    return report


def nuts_sampler(
    model: Callable,
    *,
    warmup: int,
    draws: int,
    chains: int,
    chain_method: str,
    dense_mass: bool | str,
    target_accept: float,
    max_tree_depth: int,
    progress_bar: bool,
    inverse_mass: Any = None,
) -> Any:
    """An unrun ``numpyro.infer.MCMC`` of NUTS on ``model``: ``chains`` chains of ``warmup``
    warm-up and ``draws`` kept draws, run by ``chain_method``; ``dense_mass`` as
    :func:`mass_structure` reads it, the warm-up starting from ``inverse_mass`` (NumPyro's
    form, e.g. :attr:`~sbi_churn.predictors.nuts_start.NutsStart.inverse_mass`; identity
    if None)."""
    from numpyro.infer import MCMC, NUTS, init_to_median

    kernel = NUTS(
        model,
        dense_mass=mass_structure(dense_mass),
        inverse_mass_matrix=inverse_mass,
        target_accept_prob=target_accept,
        max_tree_depth=max_tree_depth,
        # Without explicit starts (run_chains' init_params): prior medians start every chain
        # in the bulk; NumPyro's default, uniform on (-2, 2) unconstrained, starts precisions
        # at e^-2 and wastes warm-up.
        init_strategy=init_to_median(num_samples=15),
    )
    return MCMC(
        kernel,
        num_warmup=warmup,
        num_samples=draws,
        num_chains=chains,
        chain_method=chain_method,
        progress_bar=progress_bar,
    )


def run_chains(
    mcmc: Any, key: Any, model_kwargs: dict, init_params: dict | None = None
) -> tuple[dict, dict]:
    """Run ``mcmc`` from ``key`` on the model's arguments, from ``init_params`` (unconstrained,
    by site) if given: ``(draws, statistics)`` as numpy arrays ``(n_chains, n_draws, ...)``,
    statistics those of :data:`EXTRA_FIELDS`."""
    mcmc.run(key, extra_fields=EXTRA_FIELDS, init_params=init_params, **model_kwargs)
    draws = to_host(mcmc.get_samples(group_by_chain=True))
    return draws, to_host(mcmc.get_extra_fields(group_by_chain=True))


def rerun_stuck_chains(
    draws: dict,
    stats: dict,
    one_chain: Callable[[Any, dict], tuple[dict, dict]],
    key: Any,
    new_start: Callable[[int], dict],
) -> tuple[list[int], list[int]]:
    """Rerun, once each, the chains that did not move, from a new start; ``(rerun, stuck)``.

    A chain whose every kept draw of the global parameters is the same had its step size
    collapse in warm-up (its start lay where the sampler could not move), so it is no sample.
    It is sampled again by ``one_chain(chain_key, start)`` (``(draws, statistics)`` with a
    chain axis of 1, e.g. :func:`sample_chains` of one chain) with its own key (``key``
    folded with ``1 + chain``) from ``new_start(chain)``, and its draws and statistics replace
    the old ones in ``draws`` and ``stats``, in place. Returns the chains rerun and those
    still stuck after it (the diagnostics name them), and warns (:class:`StuckChainWarning`)
    when any was rerun.
    """
    import jax

    from ..population.bayes_model import GLOBAL_SITES
    from .chains import stuck_chain_headline, stuck_chains

    def stuck_now() -> list[int]:
        return stuck_chains({k: draws[k] for k in GLOBAL_SITES})

    stuck = stuck_now()
    if not stuck:
        return [], []
    n = next(iter(draws.values())).shape[0]
    for chain in stuck:
        new_draws, new_stats = one_chain(jax.random.fold_in(key, 1 + chain), new_start(chain))
        for store, new in ((draws, new_draws), (stats, new_stats)):
            for name, values in new.items():
                store[name][chain] = values[0]
    still = stuck_now()
    moved = [c for c in stuck if c not in still]
    outcome = (
        "it was rerun once from a new start and moved"
        if not still
        else f"rerun once from a new start, chain(s) {still} still did not move"
        + (f" (chain(s) {moved} did)" if moved else "")
    )
    message = f"{stuck_chain_headline(stuck, n)} (its warm-up failed); {outcome}"
    # stacklevel: this function, _sample, _fit, fit, then the caller of fit.
    warnings.warn(message, StuckChainWarning, stacklevel=5)
    return stuck, still


def mass_structure(dense_mass: bool | str) -> bool | list[tuple[str, ...]]:
    """NumPyro's ``dense_mass`` for the predictor's setting (see the class docstring)."""
    from ..population.bayes_model import GLOBAL_SITES

    if dense_mass == "globals":
        return [tuple(GLOBAL_SITES)]
    if isinstance(dense_mass, bool):
        return dense_mass
    raise SbiChurnError(f"dense_mass must be True, False or 'globals'; got {dense_mass!r}")


def to_host(arrays: dict) -> dict[str, np.ndarray]:
    """Device arrays to numpy in one transfer."""
    import jax

    return {k: np.array(v) for k, v in jax.device_get(dict(arrays)).items()}  # writable copies
