"""Where NUTS starts, and the mass matrix it starts with: the posterior mode and its curvature.

Left to itself, NUTS starts every chain at the prior medians with an identity mass matrix. In
the population model the globals' posterior sds are 0.03-0.2 in unconstrained units while a
level without telemetry keeps its prior sd of 1, so until the first mass-matrix window of the
warm-up closes, the step size is set by the narrowest direction and each iteration takes
hundreds of leapfrog steps to cross the widest: most of a default warm-up's cost
(``docs/concepts/predictors.md``). So before sampling:

1. **The mode.** L-BFGS (SciPy) on the potential ``U(x) = -log p(x | data)`` in NumPyro's
   unconstrained coordinates, from the prior medians, with the jitted gradient.
2. **The curvature of each coordinate.** Central second differences of ``U`` at the mode,

       c_j = (U(x + h e_j) + U(x - h e_j) - 2 U(x)) / h^2,   h = 0.03,

   every ``2 D + 1`` evaluation in one batched call. The initial inverse mass of coordinate
   ``j`` is ``1 / clip(c_j, 1, 10^6)``: a coordinate the data inform gets its Laplace
   variance, one they do not (or where ``U`` is not convex) keeps unit scale, the prior's
   order. Differences of values, not of gradients: in float32 the gradient's differences
   across coordinates carry the noise of the iterative difficulty solve.
3. **The starts.** Chain ``k`` starts at ``x + sqrt(1 / c) * z_k``, ``z_k ~ N(0, I)``: spread
   like the Laplace approximation, so chains that disagree after warm-up still show it in
   R-hat.

The warm-up then adapts step size and mass matrix as usual (NumPyro's windows), from a scale
that is already about right.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["NutsStart", "mode_start"]

_STEP = 0.03  # h of the second differences, in unconstrained units
_CURVATURE_RANGE = (1.0, 1e6)  # inverse-mass variances between 1e-6 and 1


@dataclass(frozen=True)
class NutsStart:
    """The mode search's outcome: what NUTS starts from.

    Attributes
    ----------
    mode, variance:
        The mode and the per-coordinate initial inverse mass, flat in NumPyro's order of the
        unconstrained coordinates; ``unravel`` takes such a vector to values by site.
    inverse_mass:
        The initial inverse mass matrix in NumPyro's form for the mass structure asked for.
    converged:
        Whether L-BFGS reported convergence; ``evaluations`` its potential evaluations.
    """

    mode: np.ndarray
    variance: np.ndarray
    unravel: Callable
    inverse_mass: Any
    converged: bool
    evaluations: int

    def starts(self, chains: int, seed: int) -> dict:
        """``chains`` starting points ``mode + sqrt(variance) * z``, ``z ~ N(0, I)`` by
        ``seed``, by site (with a leading chain axis when ``chains > 1``)."""
        import jax
        import jax.numpy as jnp

        rng = np.random.default_rng(seed)
        points = self.mode[None] + np.sqrt(self.variance)[None] * rng.normal(
            size=(chains, self.mode.size)
        )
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
    from numpyro.infer import init_to_median
    from numpyro.infer.util import initialize_model
    from scipy.optimize import minimize

    key = jax.random.PRNGKey(seed)
    info = initialize_model(
        key, model, model_kwargs=model_kwargs, init_strategy=init_to_median(num_samples=15)
    )
    x0, unravel = ravel_pytree(info.param_info.z)
    dtype = x0.dtype

    def potential(x):
        return info.potential_fn(unravel(x))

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
    points = np.concatenate([mode[None], mode + _STEP * np.eye(n), mode - _STEP * np.eye(n)])
    values = np.asarray(jax.jit(jax.vmap(potential))(jnp.asarray(points, dtype=dtype)), float)
    curvature = (values[1 : n + 1] + values[n + 1 :] - 2.0 * values[0]) / _STEP**2
    curvature = np.where(np.isfinite(curvature), curvature, _CURVATURE_RANGE[0])
    variance = 1.0 / np.clip(curvature, *_CURVATURE_RANGE)

    return NutsStart(
        mode=mode,
        variance=variance,
        unravel=unravel,
        inverse_mass=_inverse_mass(_by_site(unravel, variance), dense_blocks),
        converged=bool(result.success),
        evaluations=evaluations,
    )


def _inverse_mass(variance: dict[str, np.ndarray], dense_blocks) -> Any:
    """The per-site variances as NumPyro's ``inverse_mass_matrix`` for ``dense_blocks``."""
    import jax.numpy as jnp

    def flat(names):
        return jnp.asarray(np.concatenate([np.ravel(variance[k]) for k in names]))

    if not isinstance(dense_blocks, list):  # one matrix over every site, in sorted order
        return flat(sorted(variance))
    blocks = {names: flat(names) for names in dense_blocks}
    rest = tuple(sorted(set(variance) - {k for names in dense_blocks for k in names}))
    if rest:
        blocks[rest] = flat(rest)
    return blocks
