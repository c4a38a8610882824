"""Diagnose a posterior in plain words and draw the diagnostic plots.

Fits the Bayesian population model on simulated tables, exports it to ArviZ, runs
:func:`sbi_churn.inference.diagnostics.diagnose` (R-hat, bulk and tail ESS, divergences, E-BFMI,
PSIS-LOO with Pareto-k) and writes three plots: trace and rank plots of the population
parameters, posterior predictive bands over the levels with the telemetry on top, and the
retention curve with its band. A short fit will (rightly) fail some checks: the warnings say
what each failure means and what to try.

    python examples/diagnostics_and_plots.py --out diagnostics-example
    python examples/diagnostics_and_plots.py --levels 12 --quick   # a rough look, warnings
"""

from __future__ import annotations

from pathlib import Path

from _settings import fit_simulated_study, sampler_arguments

from sbi_churn.inference.diagnostics import diagnose
from sbi_churn.inference.model_store import predictor_to_arviz
from sbi_churn.plots.diagnostics import plot_ppc_levels, plot_retention, plot_trace_rank
from sbi_churn.population.bayes_model import POPULATION_SITES


def main() -> None:
    parser = sampler_arguments(__doc__.splitlines()[0])
    parser.add_argument("--levels", type=int, default=30, help="levels in the ladder")
    parser.add_argument("--runs", type=int, default=100, help="PPO runs per level")
    parser.add_argument("--out", type=Path, default=Path("diagnostics-example"))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    features, model = fit_simulated_study(args)
    posterior = predictor_to_arviz(model)

    report = diagnose(posterior, var_names=list(POPULATION_SITES))
    print("All checks passed." if report.ok else f"{len(report.warnings)} check(s) failed:")
    for warning in report.warnings:
        print(f"- {warning}")
    (args.out / "diagnostics.md").write_text(report.to_markdown())

    plot_trace_rank(posterior, list(POPULATION_SITES), path=args.out / "trace_rank.png")
    plot_ppc_levels(posterior, path=args.out / "ppc_levels.png")
    plot_retention(model.retention_curve(features), path=args.out / "retention.png")
    print(f"Wrote diagnostics.md, trace_rank.png, ppc_levels.png, retention.png to {args.out}")


if __name__ == "__main__":
    main()
