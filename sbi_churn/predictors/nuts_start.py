"""Where NUTS starts, and the mass matrix it starts with: the posterior mode and its curvature.

Left to itself, NUTS starts every chain at the prior medians with an identity mass matrix. In
the population model the globals' posterior sds are 0.03-0.2 in unconstrained units while a
level without telemetry keeps its prior sd of 1, so until the first mass-matrix window of the
warm-up closes, the step size is set by the narrowest direction and each iteration takes
hundreds of leapfrog steps to cross the widest: most of a default warm-up's cost
(``docs/concepts/predictors.md``). So before sampling:

1. **The mode.** L-BFGS (SciPy) on the potential ``U(x) = -log p(x | data)`` in NumPyro's
   unconstrained coordinates, from the prior medians, with the jitted gradient.
2. **The curvature.** Central differences of the gradient at the mode, with the compiled
   value-and-gradient of step 1 (``2 D`` evaluations, nothing more to compile),

       H_ij = (dU/dx_i (x + h e_j) - dU/dx_i (x - h e_j)) / (2 h),   h = 0.03,

   symmetrised, and kept only within a dense block of the mass structure (and on the
   diagonal). The initial inverse mass is the
   Laplace covariance with its curvature clipped to ``[1, 10^6]``: over a dense block
   ``V diag(1 / clip(lambda, 1, 10^6)) V^T`` from the block's eigendecomposition ``H = V
   diag(lambda) V^T``, elsewhere ``1 / clip(H_jj, 1, 10^6)``. A direction the data inform gets
   its Laplace variance, one they do not (or where ``U`` is not convex, or the gradient is not
   finite) keeps unit scale, the prior's order.
3. **The starts.** Chain ``k`` starts at ``x + L z_k``, ``L L^T`` that covariance, ``z_k ~ N(0,
   I)``: spread like the Laplace approximation, so chains that disagree after warm-up still
   show it in R-hat.

The warm-up then adapts step size and mass matrix as usual (NumPyro's windows), from a scale
that is already about right.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["NutsStart", "mode_start", "prior_medians"]

_STEP = 0.03  # h of the gradient's differences, in unconstrained units
_CURVATURE_RANGE = (1.0, 1e6)  # inverse-mass variances between 1e-6 and 1


@dataclass(frozen=True)
class NutsStart:
    """The mode search's outcome: what NUTS starts from.

    Attributes
    ----------
    mode, variance, covariance:
        The mode, the initial inverse mass (``covariance``, block diagonal: dense over each
        dense block of the mass structure, diagonal elsewhere) and its diagonal, flat in
        NumPyro's order of the unconstrained coordinates; ``unravel`` takes such a vector to
        values by site.
    inverse_mass:
        The initial inverse mass matrix in NumPyro's form for the mass structure asked for.
    converged:
        Whether L-BFGS reported convergence; ``evaluations`` its potential evaluations.
    """

    mode: np.ndarray
    variance: np.ndarray
    covariance: np.ndarray
    unravel: Callable
    inverse_mass: Any
    converged: bool
    evaluations: int

    def starts(self, chains: int, seed: int) -> dict:
        """``chains`` starting points ``mode + L z``, ``L L^T = covariance``, ``z ~ N(0, I)``
        by ``seed``, by site (with a leading chain axis when ``chains > 1``)."""
        import jax
        import jax.numpy as jnp

        rng = np.random.default_rng(seed)
        root = np.linalg.cholesky(self.covariance)
        points = self.mode[None] + rng.normal(size=(chains, self.mode.size)) @ root.T
        init = jax.vmap(self.unravel)(jnp.asarray(points))
        return {k: (v if chains > 1 else v[0]) for k, v in init.items()}

    def by_site(self, flat: np.ndarray) -> dict[str, np.ndarray]:
        """A flat vector of the unconstrained coordinates (``mode``, ``variance``) by site."""
        return _by_site(self.unravel, flat)


def _by_site(unravel: Callable, flat: np.ndarray) -> dict[str, np.ndarray]:
    import jax.numpy as jnp

    return {k: np.asarray(v) for k, v in unravel(jnp.asarray(flat)).items()}


def mode_start(
    model: Callable,
    model_kwargs: dict,
    *,
    seed: int,
    dense_blocks: bool | list[tuple[str, ...]],
) -> NutsStart:
    """The posterior mode of ``model`` on ``model_kwargs`` and its per-coordinate curvature
    (module docstring); draw chains' starts with :meth:`NutsStart.starts`. ``dense_blocks`` is
    NumPyro's ``dense_mass`` of the sampler that will use the result (``True``, ``False`` or a
    list of site-name tuples)."""
    import jax
    import jax.numpy as jnp
    from jax.flatten_util import ravel_pytree
    from numpyro.infer.util import potential_energy
    from scipy.optimize import minimize

    x0, unravel = ravel_pytree(prior_medians(model, model_kwargs, seed))
    dtype = x0.dtype

    def potential(x):
        return potential_energy(model, (), model_kwargs, unravel(x))

    value_and_grad = jax.jit(jax.value_and_grad(potential))
    evaluations = 0

    def objective(x):
        nonlocal evaluations
        evaluations += 1
        value, grad = value_and_grad(jnp.asarray(x, dtype=dtype))
        value, grad = float(value), np.asarray(grad, dtype=float)
        if not np.isfinite(value) or not np.all(np.isfinite(grad)):
            return np.inf, np.zeros_like(grad)  # L-BFGS backs off a step that left the support
        return value, grad

    start = np.asarray(x0, dtype=float)
    result = minimize(objective, start, jac=True, method="L-BFGS-B", options={"maxiter": 1000})
    mode = result.x if np.isfinite(result.fun) else start

    n = mode.size
    index = _by_site(unravel, np.arange(n, dtype=float))  # each site's flat coordinates
    blocks = [
        np.concatenate([np.ravel(index[k]) for k in names]).round().astype(int)
        for names in _dense_site_blocks(dense_blocks, sorted(index))
    ]

    def gradient(x):
        return np.asarray(value_and_grad(jnp.asarray(x, dtype=dtype))[1], dtype=float)

    steps = _STEP * np.eye(n)
    columns = np.array([(gradient(mode + e) - gradient(mode - e)) / (2.0 * _STEP) for e in steps])
    full = (columns + columns.T) / 2.0
    hessian = np.diag(np.diag(full))
    for block in blocks:
        hessian[np.ix_(block, block)] = full[np.ix_(block, block)]
    covariance = _laplace_covariance(hessian, blocks)

    return NutsStart(
        mode=mode,
        variance=np.diag(covariance).copy(),
        covariance=covariance,
        unravel=unravel,
        inverse_mass=_inverse_mass(covariance, index, dense_blocks),
        converged=bool(result.success),
        evaluations=evaluations,
    )


def prior_medians(model: Callable, model_kwargs: dict, seed: int) -> dict:
    """Each latent site's prior median (of 15 prior draws by ``seed``, NumPyro's
    ``init_to_median``) in unconstrained coordinates, by site.

    One compiled program: the model is traced with every latent site set to its median and
    only those values are returned (the likelihood, which none of them depends on, is left out
    of the computation), where NumPyro's ``initialize_model`` runs the whole model op by op
    (timings: ``docs/concepts/predictors.md``).
    """
    import jax
    from numpyro import handlers
    from numpyro.distributions.transforms import biject_to
    from numpyro.infer import init_to_median

    def medians(key):
        seeded = handlers.seed(model, rng_seed=key)
        at_medians = handlers.substitute(seeded, substitute_fn=init_to_median(num_samples=15))
        traced = handlers.trace(at_medians).get_trace(**model_kwargs)
        return {
            name: biject_to(site["fn"].support).inv(site["value"])
            for name, site in traced.items()
            if site["type"] == "sample" and not site["is_observed"]
        }

    return jax.jit(medians)(jax.random.PRNGKey(seed))


def _dense_site_blocks(dense_blocks, sites: list[str]) -> list[tuple[str, ...]]:
    """The site tuples NumPyro adapts a dense matrix over (``True``: every site, sorted)."""
    if dense_blocks is True:
        return [tuple(sites)]
    if not dense_blocks:
        return []
    return [tuple(names) for names in dense_blocks]


def _laplace_covariance(hessian: np.ndarray, blocks: list[np.ndarray]) -> np.ndarray:
    """The initial inverse mass from the curvature (module docstring): per dense block
    ``V diag(1 / clip(lambda, *_CURVATURE_RANGE)) V^T`` from the block's eigendecomposition,
    elsewhere ``1 / clip(c_j, *_CURVATURE_RANGE)``; non-finite curvature counts as the range's
    floor (unit scale)."""
    low, high = _CURVATURE_RANGE
    finite = np.where(np.isfinite(hessian), hessian, 0.0)
    diagonal = np.where(np.isfinite(np.diag(hessian)), np.diag(hessian), low)
    covariance = np.diag(1.0 / np.clip(diagonal, low, high))
    for block in blocks:
        sub = finite[np.ix_(block, block)]
        sub[np.diag_indices_from(sub)] = diagonal[block]
        eigenvalues, vectors = np.linalg.eigh(sub)
        covariance[np.ix_(block, block)] = (vectors / np.clip(eigenvalues, low, high)) @ vectors.T
    return covariance


def _inverse_mass(covariance: np.ndarray, index: dict[str, np.ndarray], dense_blocks) -> Any:
    """``covariance`` (flat coordinates) as NumPyro's ``inverse_mass_matrix`` for
    ``dense_blocks``: a matrix over each dense block (its sites' coordinates in the block's
    order), the diagonal elsewhere."""
    import jax.numpy as jnp

    def coordinates(names):
        return np.concatenate([np.ravel(index[k]) for k in names]).round().astype(int)

    if dense_blocks is True:  # one matrix over every site, in sorted order
        at = coordinates(sorted(index))
        return jnp.asarray(covariance[np.ix_(at, at)])
    if not dense_blocks:
        return jnp.asarray(np.diag(covariance)[coordinates(sorted(index))])
    blocks = {}
    for names in dense_blocks:
        at = coordinates(names)
        blocks[tuple(names)] = jnp.asarray(covariance[np.ix_(at, at)])
    rest = tuple(sorted(set(index) - {k for names in dense_blocks for k in names}))
    if rest:
        blocks[rest] = jnp.asarray(np.diag(covariance)[coordinates(rest)])
    return blocks
