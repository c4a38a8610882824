"""One object for the sampler settings of a Bayesian fit, passed whole from the command line
(or a script) to :class:`~sbi_churn.predictors.bayesian.BayesianPopulationPredictor`.

The type grid has its own: :class:`~sbi_churn.population.typegrid.TypeGrid`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..tables.errors import SbiChurnError

__all__ = ["SamplerSettings", "check_residual_centre", "check_scale_precision"]


@dataclass(frozen=True)
class SamplerSettings:
    """NUTS settings of one fit of the population model.

    ``chains`` chains of ``warmup`` warm-up and ``draws`` kept draws each, ``seed``,
    ``target_accept`` (NUTS's target acceptance probability), ``max_tree_depth`` (at most
    ``2^depth - 1`` leapfrog steps a draw), and the observed residuals' coordinates:
    ``scale_precision`` (``None``, a positive number or ``"pilot"``) and ``residual_centre``
    (``None`` or ``"pilot"``); the predictor's docstring says what each does. Bad values raise
    :class:`~sbi_churn.tables.errors.SbiChurnError` naming the setting.
    """

    chains: int = 4
    warmup: int = 1000
    draws: int = 1000
    seed: int = 0
    target_accept: float = 0.85
    max_tree_depth: int = 8
    scale_precision: float | str | None = None
    residual_centre: str | None = None

    def __post_init__(self) -> None:
        for name in ("chains", "warmup", "draws", "max_tree_depth"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise SbiChurnError(f"{name} must be a whole number >= 1; got {value!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise SbiChurnError(f"seed must be a whole number; got {self.seed!r}")
        if not 0 < float(self.target_accept) < 1:
            raise SbiChurnError(f"target_accept must be in (0, 1); got {self.target_accept!r}")
        if self.scale_precision is not None:
            object.__setattr__(self, "scale_precision", check_scale_precision(self.scale_precision))
        if self.residual_centre not in (None, "pilot"):
            check_residual_centre(self.residual_centre)  # a stored centre: checked, kept

    def predictor_params(self) -> dict[str, Any]:
        """The settings under :class:`BayesianPopulationPredictor`'s parameter names."""
        return {
            "num_chains": self.chains,
            "num_warmup": self.warmup,
            "num_samples": self.draws,
            "seed": self.seed,
            "target_accept": self.target_accept,
            "max_tree_depth": self.max_tree_depth,
            "scale_precision": self.scale_precision,
            "residual_centre": self.residual_centre,
        }

    def describe(self) -> str:
        """One line for a report, e.g. ``4 chains x (250 warm-up + 250 draws), seed 0, ...``."""
        return (
            f"{self.chains} chains x ({self.warmup} warm-up + {self.draws} draws), seed "
            f"{self.seed}, target_accept {self.target_accept}, max tree depth "
            f"{self.max_tree_depth}"
        )

    def replace(self, **changes: Any) -> SamplerSettings:
        """A copy with ``changes`` (checked like the original)."""
        return dataclasses.replace(self, **changes)


def check_scale_precision(value: float | str) -> float | str:
    """``"pilot"`` or a positive finite float, else an error naming the value (the one rule
    for ``scale_precision``, used by the predictor, the CLI and the SBC benchmark)."""
    if value == "pilot":
        return value
    try:
        kappa_0 = float(value)
    except (TypeError, ValueError):
        kappa_0 = float("nan")
    if not (np.isfinite(kappa_0) and kappa_0 > 0):
        raise SbiChurnError(f"scale_precision must be a positive number or 'pilot'; got {value!r}")
    return kappa_0


def check_residual_centre(value: Any, n_observed: int | None = None) -> Any:
    """``None``, ``"pilot"`` or a :class:`~sbi_churn.population.centring.ResidualCentre`
    (from one or a mapping with its fields, ``residual`` holding ``n_observed`` numbers),
    else an error naming what is wrong."""
    from ..population.centring import ResidualCentre

    if value is None or value == "pilot":
        return value
    if isinstance(value, ResidualCentre):
        fields = value.to_dict()
    elif isinstance(value, dict) and set(value) == {"residual", "pass_precision", "difficulty_sd"}:
        fields = value
    else:
        raise SbiChurnError(
            "residual_centre must be None, 'pilot' or a mapping with residual, pass_precision "
            f"and difficulty_sd; got {value!r:.200}"
        )
    try:
        centre = ResidualCentre(**fields)
    except (TypeError, ValueError) as error:
        raise SbiChurnError(f"bad residual_centre: {error}") from None
    if n_observed is not None and centre.residual.size != n_observed:
        raise SbiChurnError(
            f"residual_centre has {centre.residual.size} residuals but the Human table has "
            f"{n_observed} levels with telemetry; a centre belongs to the telemetry it was "
            "fitted on"
        )
    return centre
