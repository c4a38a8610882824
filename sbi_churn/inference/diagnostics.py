"""MCMC and model-fit diagnostics of a posterior, with plain-words warnings.

:func:`diagnose` reads an ArviZ object (either stack, through
:mod:`sbi_churn.inference.arviz_compat`) and returns a :class:`DiagnosticsReport`: whether
every chain moved, the per-parameter table (mean, sd, interval, R-hat, bulk and tail ESS),
divergent transitions per chain, E-BFMI per chain, PSIS-LOO (elpd and Pareto-k) per observed
site, and one warning for each check that fails. The thresholds are the usual
ones (Vehtari et al. 2021 for R-hat and ESS; Betancourt 2016 for E-BFMI; Vehtari et al. 2024 for
Pareto-k):

=================  ==========  ==================================================
check              warns when  what it means
=================  ==========  ==================================================
chain moved        all draws   that chain's warm-up failed: its draws are no sample
                   the same
R-hat              > 1.01      chains disagree: the sampler has not converged
bulk ESS           < 400       too few effectively independent draws for means
tail ESS           < 400       too few for the interval ends (5 %, 95 %)
divergences        > 0         the sampler met curvature it cannot follow: biased
E-BFMI             < 0.3       momentum resampling explores the energy poorly
Pareto-k           > 0.7       LOO is unreliable there: an influential observation
=================  ==========  ==================================================
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from ..predictors.chains import stuck_chain_headline, stuck_chain_message, stuck_chains
from . import arviz_compat as azc

__all__ = [
    "DISAGREE_R_HAT",
    "LOO_INVALID",
    "LOO_MIN_DRAWS",
    "THRESHOLDS",
    "DiagnosticsReport",
    "diagnose",
    "stuck_chains",
]

#: Fewest posterior draws (chains x draws) for PSIS-LOO: with fewer, the Pareto tail of the
#: importance weights has under 5 draws (ArviZ 1.x refuses it; ArviZ 0.x fits it regardless).
LOO_MIN_DRAWS = 25
#: The limits each check uses (see the module docstring).
#: Why the population model's fits leave PSIS-LOO out (a note of their reports).
LOO_INVALID = (
    "PSIS-LOO: not run. A level's likelihood depends on the telemetry of the levels before it "
    "(their difficulties, solved from their pass rates, set who reaches it), so leaving one "
    "level out changes every later level's likelihood too, and importance sampling from the "
    "full posterior does not stand in for that refit. Compare models by K-fold cross-validation "
    "over levels (`sbi-churn evaluate`), or by the future-levels split (`sbi-churn forecast`); "
    "`sbi-churn diagnose --loo` runs it anyway."
)
THRESHOLDS = {"r_hat": 1.01, "ess_bulk": 400.0, "ess_tail": 400.0, "bfmi": 0.3, "pareto_k": 0.7}
#: R-hat above which the chains are taken to have found different answers (not merely to need
#: more draws): the report then says its intervals are not usable.
DISAGREE_R_HAT = 1.1


@dataclass
class DiagnosticsReport:
    """What :func:`diagnose` found.

    Attributes
    ----------
    parameters:
        :func:`sbi_churn.inference.arviz_compat.summary` table, one row per scalar entry.
    n_chains, n_draws:
        Chains and kept draws per chain.
    divergences:
        Divergent transitions per chain, ``(n_chains,)``; ``None`` if not recorded.
    bfmi:
        E-BFMI per chain, ``(n_chains,)``; ``None`` if energies were not recorded.
    stuck_chains:
        Chains whose every draw of every checked variable is the same (0-based).
    loo:
        Observed site (or ``a+b`` for the joint, whole-level LOO) -> LOO result.
    warnings:
        One plain-words message per failed check: what is wrong, what it means, what to try.
    notes:
        Checks that could not run, and why (e.g. energies not recorded, so no E-BFMI).
    """

    parameters: pd.DataFrame
    n_chains: int
    n_draws: int
    divergences: np.ndarray | None
    bfmi: np.ndarray | None
    stuck_chains: list[int] = field(default_factory=list)
    loo: dict[str, azc.LooResult] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """True when every check passed."""
        return not self.warnings

    def disagreement(self) -> str | None:
        """Plain words when the chains found different answers, else ``None``.

        That is a chain that never moved, or an R-hat above :data:`DISAGREE_R_HAT` (the chains'
        spreads differ by more than a tenth of their pooled spread): more draws will not fix
        it, the chains sit in different regions (several modes, or one chain stuck in a
        corner), and the pooled draws mix them, so intervals from them are not usable.
        """
        worst = self.by_variable()["r_hat_max"].dropna()
        high = worst[worst > DISAGREE_R_HAT].sort_values(ascending=False)
        if not (len(high) or self.stuck_chains):
            return None
        why = []
        if len(high):
            names = ", ".join(f"{name} ({value:.2f})" for name, value in high.iloc[:3].items())
            why.append(f"R-hat above {DISAGREE_R_HAT} for {names}")
        if self.stuck_chains:
            why.append(stuck_chain_headline(self.stuck_chains, self.n_chains))
        return (
            f"The chains disagree ({'; '.join(why)}): they found different answers, and the "
            "intervals mix them, so they are not usable. Do not act on these numbers: refit "
            "with more warm-up (--warmup), another --seed, or --target-accept 0.95, and check "
            "that the chains then agree."
        )

    def by_variable(self) -> pd.DataFrame:
        """Worst case per variable: max R-hat, min bulk and tail ESS, number of entries."""
        grouped = self.parameters.groupby("variable", sort=False)
        return pd.DataFrame(
            {
                "entries": grouped.size(),
                "r_hat_max": grouped["r_hat"].max(),
                "ess_bulk_min": grouped["ess_bulk"].min(),
                "ess_tail_min": grouped["ess_tail"].min(),
            }
        )

    def to_markdown(self) -> str:
        """The report as Markdown: verdict, warnings, sampler checks, LOO, parameter tables."""
        lines = ["# Posterior diagnostics", ""]
        lines.append(f"{self.n_chains} chains x {self.n_draws} draws.")
        lines.append("")
        if self.ok:
            lines += ["**All checks passed.**", ""]
        else:
            lines += [f"**{len(self.warnings)} check(s) failed:**", ""]
            lines += [f"- {w}" for w in self.warnings]
            lines.append("")
        if self.notes:
            lines += ["Not checked:", ""] + [f"- {n}" for n in self.notes] + [""]
        lines += ["## Sampler", "", "| chain | divergences | E-BFMI |", "|---|---|---|"]
        for c in range(self.n_chains):
            div = "n/a" if self.divergences is None else str(int(self.divergences[c]))
            bf = "not recorded" if self.bfmi is None else f"{self.bfmi[c]:.3f}"
            lines.append(f"| {c} | {div} | {bf} |")
        lines.append("")
        if self.loo:
            lines += ["## PSIS-LOO", ""]
            lines += ["| observed | elpd | se | p_loo | k <= 0.7 | 0.7 < k <= 1 | k > 1 |"]
            lines += ["|---|---|---|---|---|---|---|"]
            for name, res in self.loo.items():
                counts = list(res.k_counts(THRESHOLDS["pareto_k"]).values())
                lines.append(
                    f"| {name} | {res.elpd:.1f} | {res.se:.1f} | {res.p_loo:.1f} | "
                    + " | ".join(str(c) for c in counts)
                    + " |"
                )
            lines.append("")
        lines += ["## Parameters (worst entry per variable)", ""]
        lines.append(
            _table(self.by_variable(), {"r_hat_max": 3, "ess_bulk_min": 0, "ess_tail_min": 0})
        )
        scalars = self.parameters[self.parameters["position"] == ""]
        if len(scalars):
            lines += ["", "## Scalar parameters", ""]
            cols = ["mean", "sd", "lo", "hi", "ess_bulk", "ess_tail", "r_hat"]
            digits = {
                "mean": 4,
                "sd": 4,
                "lo": 4,
                "hi": 4,
                "ess_bulk": 0,
                "ess_tail": 0,
                "r_hat": 3,
            }
            lines.append(_table(scalars[cols], digits))
        return "\n".join(lines) + "\n"


def _table(df: pd.DataFrame, digits: dict[str, int]) -> str:
    """A Markdown table without the optional ``tabulate`` dependency."""
    head = ["", *map(str, df.columns)]
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, row in df.astype(object).iterrows():
        cells = [str(label)]
        for col in df.columns:
            value = row[col]
            if col in digits and isinstance(value, (int, float, np.number)) and np.isfinite(value):
                cells.append(f"{value:.{digits[col]}f}")
            else:
                cells.append(str(value))
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows)


def diagnose(
    obj: Any, var_names: list[str] | None = None, *, loo: bool = True
) -> DiagnosticsReport:
    """Run every check on an ArviZ object and collect plain-words warnings.

    ``var_names`` restricts the convergence checks to those posterior variables (default:
    all). With ``loo``, LOO runs per observed site of the ``log_likelihood`` group, and
    jointly (whole levels) when there are several sites of the same shape. ``loo=False``
    leaves it out with a note saying why (:data:`LOO_INVALID`): what the population model's
    fits do, since a level's likelihood there depends on the levels before it.
    """
    table = azc.summary(obj, var_names)
    post = azc.group(obj, "posterior")
    n_chains, n_draws = post.sizes["chain"], post.sizes["draw"]
    has_stats = "sample_stats" in azc.groups(obj)
    stats = azc.group(obj, "sample_stats") if has_stats else None
    divergences = azc.divergences(obj) if stats is not None and "diverging" in stats else None
    bfmi = azc.bfmi(obj)
    results = {}
    has_ll = "log_likelihood" in azc.groups(obj)
    too_few = n_chains * n_draws < LOO_MIN_DRAWS
    if has_ll and not too_few and loo:
        sites = sorted(azc.group(obj, "log_likelihood").data_vars)
        for site in sites:
            results[site] = azc.loo(obj, site)
        if len(sites) > 1:
            try:
                joint = azc.loo(obj)
                results[joint.var_name] = joint
            except ValueError:  # sites over different observations: no joint LOO
                pass
    stuck = stuck_chains(post, var_names) if n_draws > 1 else []
    report = DiagnosticsReport(table, n_chains, n_draws, divergences, bfmi, stuck, results)
    report.warnings = _warnings(report)
    if divergences is None:
        report.notes.append(
            "divergences: the sampler did not record 'diverging' in its sample stats."
        )
    if bfmi is None:
        report.notes.append(
            "E-BFMI: the sampler did not record energies; run NUTS with "
            "extra_fields=('diverging', 'energy') to check it."
        )
    if not loo:
        report.notes.append(LOO_INVALID)
    elif has_ll and too_few:
        report.notes.append(
            f"PSIS-LOO: skipped, {n_chains * n_draws} posterior draws are too few to fit the "
            f"Pareto tail of the importance weights (at least {LOO_MIN_DRAWS}); run more "
            "draws (--draws)."
        )
    elif not results:
        report.notes.append("PSIS-LOO: the posterior has no log_likelihood group.")
    return report


def _worst(bad: pd.DataFrame, column: str, largest: bool, show: int = 6) -> str:
    """Per variable, worst first: how many entries fail and the worst one, in words."""
    parts = []
    for name, rows in bad.groupby("variable", sort=False):
        worst = rows[column].idxmax() if largest else rows[column].idxmin()
        value = rows.loc[worst, column]
        text = f"{value:.3f}" if column == "r_hat" else f"{value:.0f}"
        if rows["position"].iloc[0] == "":
            parts.append((value, f"{name} ({text})"))
        else:
            n = len(rows)
            entries = f"{n} entr{'y' if n == 1 else 'ies'}"
            parts.append((value, f"{name} ({entries}, worst {worst}: {text})"))
    parts.sort(key=lambda p: p[0], reverse=largest)
    words = "; ".join(text for _, text in parts[:show])
    if len(parts) > show:
        words += f"; and {len(parts) - show} more variables"
    return words


def _warnings(report: DiagnosticsReport) -> list[str]:
    t, out = report.parameters, []
    total = report.n_chains * report.n_draws
    if report.stuck_chains:
        message = stuck_chain_message(report.stuck_chains, report.n_chains)
        out.append(message[0].upper() + message[1:])
    bad = t[t["r_hat"] > THRESHOLDS["r_hat"]]
    if len(bad):
        out.append(
            f"R-hat is above {THRESHOLDS['r_hat']} for {_worst(bad, 'r_hat', True)}: the chains "
            "disagree, so the sampler has not converged and the estimates cannot be trusted. "
            "Try more warm-up (--warmup) and more draws; if it persists, reparameterise the "
            "variable or tighten its prior."
        )
    if report.n_chains < 2:
        out.append(
            "Only one chain was run, so R-hat cannot show non-convergence. Run at least 4 "
            "chains (--chains 4)."
        )
    for column, label, use in (
        ("ess_bulk", "Bulk ESS", "posterior means and medians"),
        ("ess_tail", "Tail ESS", "the interval ends (5 % and 95 % quantiles)"),
    ):
        bad = t[t[column] < THRESHOLDS[column]]
        if len(bad):
            out.append(
                f"{label} is below {THRESHOLDS[column]:.0f} for {_worst(bad, column, False)} "
                f"(of {total} draws): too few effectively independent draws for {use}. "
                "Run more draws (--draws) or more chains; low ESS with many leapfrog steps "
                "points to poor geometry: reparameterise or use a dense mass matrix."
            )
    if report.divergences is not None and report.divergences.sum() > 0:
        n = int(report.divergences.sum())
        out.append(
            f"{n} divergent transition{'s' if n > 1 else ''} ({n / total:.2%} of draws, per "
            f"chain {report.divergences.tolist()}): the sampler met curvature it cannot "
            "follow, so the posterior is biased where it diverged. Raise target_accept "
            "(e.g. 0.95) for smaller steps; if divergences remain, reparameterise the "
            "hierarchical scales (non-centred) or tighten their priors."
        )
    if report.bfmi is not None:
        low = np.flatnonzero(report.bfmi < THRESHOLDS["bfmi"])
        if low.size:
            values = ", ".join(f"chain {c}: {report.bfmi[c]:.2f}" for c in low)
            out.append(
                f"E-BFMI is below {THRESHOLDS['bfmi']} ({values}): the momentum resampling "
                "explores the energy distribution poorly, usually because of heavy tails or "
                "a scale parameter that funnels. Reparameterise (non-centred, log scale) or "
                "give the scale parameters tighter priors; longer warm-up can help."
            )
    for name, res in report.loo.items():
        k = res.pareto_k
        high = k[k > THRESHOLDS["pareto_k"]]
        if len(high):
            flagged = ", ".join(str(i) for i in high.sort_values(ascending=False).index[:10])
            more = "" if len(high) <= 10 else f" and {len(high) - 10} more"
            out.append(
                f"PSIS-LOO for {name}: Pareto-k above {THRESHOLDS['pareto_k']} at "
                f"{len(high)} of {len(k)} observations (levels {flagged}{more}): those levels "
                "are so influential that leaving one out changes the posterior a lot, so "
                "the LOO estimate is unreliable there. Check the flagged levels' telemetry "
                "and features for errors or outliers; if they are right, the model misfits "
                "them (consider a more robust likelihood or K-fold cross-validation)."
                + (_MANY_FLAGGED if len(high) >= max(3, 0.1 * len(k)) else "")
            )
    return out


# Added to the Pareto-k warning when at least a tenth of the levels (and 3) are flagged.
_MANY_FLAGGED = (
    " So many flagged levels usually mean that each level has a parameter of its own (in the "
    "population model, its difficulty residual), which leaving its telemetry out takes away: "
    "importance sampling cannot stand in for that refit, whether or not the model fits. "
    "Compare models by K-fold cross-validation over levels (`sbi-churn evaluate`) instead."
)
