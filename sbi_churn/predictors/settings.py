"""One object for the sampler settings of a Bayesian fit, passed whole from the command line
(or a script) to :class:`~sbi_churn.predictors.bayesian.BayesianPopulationPredictor`.

The type grid has its own: :class:`~sbi_churn.population.typegrid.TypeGrid`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from ..tables.errors import SbiChurnError

__all__ = ["FORECAST_SAMPLER", "SamplerSettings"]


@dataclass(frozen=True)
class SamplerSettings:
    """NUTS settings of one fit of the population model.

    ``chains`` chains of ``warmup`` warm-up and ``draws`` kept draws each, ``seed``,
    ``target_accept`` (NUTS's target acceptance probability), ``max_tree_depth`` (at most
    ``2^depth - 1`` leapfrog steps a draw). Bad values raise
    :class:`~sbi_churn.tables.errors.SbiChurnError` naming the setting.
    """

    chains: int = 4
    warmup: int = 1000
    draws: int = 1000
    seed: int = 0
    target_accept: float = 0.85
    max_tree_depth: int = 8

    def __post_init__(self) -> None:
        for name in ("chains", "warmup", "draws", "max_tree_depth"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise SbiChurnError(f"{name} must be a whole number >= 1; got {value!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise SbiChurnError(f"seed must be a whole number; got {self.seed!r}")
        if not 0 < float(self.target_accept) < 1:
            raise SbiChurnError(f"target_accept must be in (0, 1); got {self.target_accept!r}")

    def predictor_params(self) -> dict[str, Any]:
        """The settings under :class:`BayesianPopulationPredictor`'s parameter names."""
        return {
            "num_chains": self.chains,
            "num_warmup": self.warmup,
            "num_samples": self.draws,
            "seed": self.seed,
            "target_accept": self.target_accept,
            "max_tree_depth": self.max_tree_depth,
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


FORECAST_SAMPLER = SamplerSettings(warmup=250, draws=400)
"""The budget of ``sbi-churn forecast`` (and of the worlds benchmark that scores it): 4 chains
of 250 warm-up iterations and 400 draws, enough for a bulk and tail ESS of 400 for every global
of the bundled forecast with R-hat below 1.01 (``docs/concepts/predictors.md``)."""
