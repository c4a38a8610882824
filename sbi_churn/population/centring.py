"""Where the population model centres the observed levels' difficulty residuals: the
pilot-centred coordinates of :func:`~sbi_churn.population.bayes_model.population_model` (its
module docstring gives the math), and the observed pass rates' information ``p_l (1 - p_l)``
that scales both of its residual coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["ResidualCentre", "centre_at", "observed_rows", "pass_information"]


@dataclass(frozen=True)
class ResidualCentre:
    """Where the observed levels' residuals are centred (``bayes_model``'s docstring).

    ``residual`` holds a pilot run's posterior mean ``r*_l`` of each observed level's residual
    ``r_l = delta_l - a - x_l . beta``, in the order of the model's ``observed_levels``;
    ``pass_precision`` and ``difficulty_sd`` its medians ``kappa*`` and ``sd*``. All three
    come from the data (a pilot fit), so any values give the same model.
    """

    residual: np.ndarray
    pass_precision: float
    difficulty_sd: float

    def __post_init__(self) -> None:
        residual = np.asarray(self.residual, dtype=float)
        if residual.ndim != 1 or not np.all(np.isfinite(residual)):
            raise ValueError("residual_centre.residual must be a 1-d array of finite numbers")
        for name in ("pass_precision", "difficulty_sd"):
            value = float(getattr(self, name))
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"residual_centre.{name} must be a positive number; got {value}")
            object.__setattr__(self, name, value)
        object.__setattr__(self, "residual", residual)

    def data_residual(self, information, rows) -> np.ndarray:
        """``rhat_l = r*_l / w*_l`` of the residuals at ``rows``: what the data imply before
        shrinkage to 0, ``w*_l = kappa* I_l / (1 / sd*^2 + kappa* I_l)`` with ``I_l`` the
        levels' ``information`` (``p_l (1 - p_l)``, in ``rows`` order)."""
        info = np.asarray(information, dtype=float)
        k_star, sd_star = self.pass_precision, self.difficulty_sd
        return self.residual[rows] * (1.0 / sd_star**2 + k_star * info) / (k_star * info)

    def to_dict(self) -> dict:
        """JSON-ready form (the stored model keeps it so loading needs no pilot run)."""
        return {
            "residual": [float(r) for r in self.residual],
            "pass_precision": self.pass_precision,
            "difficulty_sd": self.difficulty_sd,
        }


def observed_rows(observed_levels) -> np.ndarray:
    """``row[l]``: the position of level ``l`` in ``observed_levels`` (0-based levels)."""
    row = np.empty(int(np.max(observed_levels)) + 1, dtype=int)
    row[np.asarray(observed_levels)] = np.arange(len(observed_levels))
    return row


def centre_at(centre: ResidualCentre, observed_levels, levels: np.ndarray, info, pass_rate):
    """``rhat_l`` of ``levels`` (all observed, in that order) from a :class:`ResidualCentre`."""
    if pass_rate is None or isinstance(pass_rate, jax.core.Tracer):
        raise ValueError("residual_centre needs the observed pass rates as concrete arrays")
    if centre.residual.size != len(observed_levels):
        raise ValueError(
            f"residual_centre has {centre.residual.size} residuals but there are "
            f"{len(observed_levels)} observed levels"
        )
    row = observed_rows(observed_levels)
    return centre.data_residual(np.asarray(info), row[levels])


def pass_information(pass_rate, observed_levels, levels: np.ndarray):
    """``p_l (1 - p_l)`` at ``levels`` (all observed): the observed pass rate clipped to
    [0.02, 0.98], or 0.5 without data.

    In float64 numpy when the data are concrete, in jnp when ``MCMC(jit_model_args=True)``
    passes them traced (as the SBC benchmark does, to compile once for every replication).
    """
    if pass_rate is None:
        return np.full(levels.size, 0.25)
    row = observed_rows(observed_levels)
    xp = jnp if isinstance(pass_rate, jax.core.Tracer) else np
    rates = xp.asarray(pass_rate) if xp is jnp else np.asarray(pass_rate, dtype=float)
    p_hat = xp.clip(rates[row[levels]], 0.02, 0.98)
    return p_hat * (1.0 - p_hat)
