"""The diagnostics of a stored fit (``fit``, ``forecast``, ``predict``) and the verdict that
``fit`` and ``forecast`` end with."""

from __future__ import annotations

from typing import Any

import click


def model_diagnostics(posterior: Any) -> Any:
    """The :class:`~sbi_churn.inference.diagnostics.DiagnosticsReport` of the population
    model's parameters in ``posterior``, without PSIS-LOO (invalid by design for a model with a
    difficulty residual per level)."""
    from ..inference.diagnostics import diagnose
    from ..reports.posterior import model_parameters

    return diagnose(posterior, var_names=model_parameters(posterior), loo=False)


def echo_verdict(report: Any) -> str:
    """Print, in red, why the intervals are not usable when the chains disagree
    (:meth:`~sbi_churn.inference.diagnostics.DiagnosticsReport.disagreement`); return the
    verdict's words for the command's last line."""
    disagree = report.disagreement()
    if disagree:
        click.secho(f"Not usable: {disagree}", fg="red", bold=True, err=True)
    verdict = "all diagnostics passed" if report.ok else f"{len(report.warnings)} warning(s)"
    return verdict + ("; the chains disagree, intervals not usable" if disagree else "")
