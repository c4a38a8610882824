"""Checks on a sampler's chains that a fit acts on: chains that never moved after warm-up.

A NUTS chain whose step size collapsed during warm-up keeps its first kept draw for ever: it is
no sample of the posterior, and R-hat only says that chains disagree. The Bayesian predictor
reruns such a chain (see :meth:`~sbi_churn.predictors.bayesian.BayesianPopulationPredictor.fit`),
and :func:`~sbi_churn.inference.diagnostics.diagnose` names one in plain words.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["stuck_chain_headline", "stuck_chain_message", "stuck_chains"]


def stuck_chains(posterior: Any, var_names: list[str] | None = None) -> list[int]:
    """Chains (0-based) in which every draw of every variable equals the chain's first draw.

    ``posterior`` is the posterior group (an xarray Dataset or DataTree node with ``chain`` and
    ``draw`` dimensions) or a mapping of arrays ``(n_chains, n_draws, ...)``. Such a chain
    never accepted a move after warm-up, typically because its step size collapsed.
    """
    names = list(var_names) if var_names else list(_variables(posterior))
    moved = None
    for name in names:
        values = _chain_draw_array(posterior[name])
        flat = values.reshape(values.shape[0], values.shape[1], -1)
        varies = np.any(flat != flat[:, :1], axis=(1, 2))
        moved = varies if moved is None else moved | varies
    return [] if moved is None else [int(c) for c in np.flatnonzero(~moved)]


def _variables(posterior: Any):
    return posterior.data_vars if hasattr(posterior, "data_vars") else posterior.keys()


def _chain_draw_array(values: Any) -> np.ndarray:
    if hasattr(values, "transpose") and hasattr(values, "dims"):
        values = values.transpose("chain", "draw", ...).values
    return np.asarray(values)


def stuck_chain_headline(chains: list[int], n_chains: int) -> str:
    """Which chains did not move, e.g. ``chain 2 of 0-3 did not move``."""
    who = "chain" if len(chains) == 1 else "chains"
    return f"{who} {', '.join(str(c) for c in chains)} of 0-{n_chains - 1} did not move"


def stuck_chain_message(chains: list[int], n_chains: int) -> str:
    """Plain words for chains that did not move, e.g. ``chain 2 of 0-3 did not move: ...``."""
    its = "its" if len(chains) == 1 else "their"
    return (
        f"{stuck_chain_headline(chains, n_chains)}: all "
        f"{its} draws are the same, so {its} warm-up failed (the step size collapsed) and "
        f"{its} draws are not a sample of the posterior; the R-hat and ESS figures follow "
        "from it. Refit with another --seed; if it happens again, the sampler's start lies "
        "in a region of the posterior it cannot leave."
    )
