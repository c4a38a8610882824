"""Files and Markdown of :func:`sbi_churn.studies.reproduction.reproduce`: tables, figures, report.

:func:`write_outputs` writes to one flat folder (the fit cache aside)::

    reproduction.md              the report, linking everything below
    table1.csv, table1.md        Table 1: every configuration, every score (mean, sd over folds)
    table1_paper.csv             the paper's Table 1
    folds.csv, predictions.csv   per-fold scores; held-out predictions (each level once)
    fig2_correlation.{png,csv}   Figure 2: Spearman rho vs best-run percentage (DRL runs)
    fig3_mse_boxplots.png        Figure 3: MSE per fold, per configuration
    fig4_5_pass_vs_churn.png     Figures 4-5: churn vs pass rate by level group
    predicted_vs_human_*.png     predicted against human rates, best configurations
    table2.{csv,md}              Table 2 (when the hardest-levels runs exist)
    findings.csv                 the paper's findings, checked

With ``docs_page``, the report's body also replaces the part of that Markdown page between
``<!-- reproduce:begin -->`` and ``<!-- reproduce:end -->``, and its figures and CSV tables are
copied next to it (``docs/results.md`` -> ``docs/results/``), so the page is the command's
output and never typed by hand.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import pandas as pd

from ..studies.paper_findings import PAPER_FIGURE2, PAPER_TABLE1, PAPER_TABLE2
from ..studies.reproduction import ReproductionResult
from ..tables.errors import SbiChurnError
from ..virtual_humans import BUNDLED_DIR as BUNDLED

__all__ = ["BEGIN", "END", "check_docs_page", "render_report", "update_docs_page", "write_outputs"]

BEGIN, END = "<!-- reproduce:begin -->", "<!-- reproduce:end -->"
ORIGINALS = ("Baseline-DRL-F16", "Extended-DRL-F16")

_KEYS = ["predictor", "agent", "feature_set"]


def _label(row) -> str:
    return f"{str(row['predictor']).capitalize()}-{row['agent']}-{row['feature_set']}"


def _chosen(result: ReproductionResult) -> dict[str, str]:
    """Configurations whose predictions are plotted: label -> role."""
    t1 = result.table1.assign(label=result.table1.apply(_label, axis=1))
    point = t1[t1["predictor"] != "bayesian"]
    chosen = {}
    if "Extended-DRL-F16" in set(t1["label"]):
        chosen["Extended-DRL-F16"] = "the paper's original best"
    chosen[point.loc[point["pass_mse_mean"].idxmin(), "label"]] = "best of the 12"
    bayes = t1[t1["predictor"] == "bayesian"]
    if len(bayes):
        chosen.setdefault(bayes.loc[bayes["pass_mse_mean"].idxmin(), "label"], "best Bayesian")
    return chosen


def write_outputs(
    result: ReproductionResult,
    out: str | Path,
    *,
    docs_page: str | Path | None = None,
    command: str | None = None,
    wall_s: float | None = None,
) -> Path:
    """Write every table, figure and ``reproduction.md`` under ``out``; return the report."""
    from ..plots.correlation import plot_best_run_correlation
    from ..plots.evaluation import (
        plot_human_vs_predicted,
        plot_mse_boxplots,
        plot_pass_churn_scatter,
    )
    from ..studies.evaluation import table1_markdown
    from ..tables.io import write_table

    if docs_page is not None:
        check_docs_page(docs_page)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_table(result.table1, out / "table1.csv")
    (out / "table1.md").write_text(table1_markdown(result.table1))
    write_table(PAPER_TABLE1, out / "table1_paper.csv")
    write_table(result.folds, out / "folds.csv")
    write_table(result.predictions, out / "predictions.csv")
    write_table(result.correlation, out / "fig2_correlation.csv")
    plot_best_run_correlation(result.correlation, out / "fig2_correlation.png")
    plot_mse_boxplots(result.folds, out / "fig3_mse_boxplots.png", originals=ORIGINALS)
    preds = result.predictions.assign(label=result.predictions.apply(_label, axis=1))
    human = result.tables.human
    scatter = {"Human": human}
    for label in _chosen(result):
        mine = preds[preds["label"] == label].sort_values("level")
        scatter[label] = mine
        plot_human_vs_predicted(mine, out / f"predicted_vs_human_{label}.png", title=label)
    plot_pass_churn_scatter(scatter, out / "fig4_5_pass_vs_churn.png")
    if result.table2 is not None:
        write_table(result.table2, out / "table2.csv")
        (out / "table2.md").write_text(result.table2_markdown)
    write_table(pd.DataFrame([vars(f) for f in result.findings]), out / "findings.csv")
    body = render_report(result, command=command, wall_s=wall_s)
    report = out / "reproduction.md"
    report.write_text("# Reproduction of the paper's results\n\n" + body)
    if docs_page is not None:
        update_docs_page(result, out, docs_page, command=command, wall_s=wall_s)
    return report


def check_docs_page(page: str | Path) -> str:
    """The page's text, if it has the ``reproduce:begin`` and ``reproduce:end`` markers."""
    page = Path(page)
    text = page.read_text() if page.is_file() else ""
    if BEGIN not in text or END not in text or text.index(BEGIN) > text.index(END):
        raise SbiChurnError(
            f"{page}: no {BEGIN} ... {END} section to fill; add the two lines where the results go"
        )
    return text


def update_docs_page(
    result: ReproductionResult,
    out: str | Path,
    page: str | Path,
    *,
    command: str | None = None,
    wall_s: float | None = None,
) -> Path:
    """Put the report between the page's markers; copy the files it links beside the page.

    ``docs/results.md`` gets its files in ``docs/results/`` (PNG and CSV files there that the
    report no longer links are removed).
    """
    page, out = Path(page), Path(out)
    text = check_docs_page(page)
    assets = page.parent / page.stem
    linked: list[str] = []

    def link(name: str) -> str:
        linked.append(name)
        return f"{page.stem}/{name}"

    body = render_report(result, link=link, command=command, wall_s=wall_s)
    assets.mkdir(parents=True, exist_ok=True)
    for stale in assets.iterdir():
        # The folder is the command's: figures of configurations no longer plotted go.
        if stale.is_file() and stale.suffix in (".png", ".csv") and stale.name not in linked:
            stale.unlink()
    for name in linked:
        shutil.copyfile(out / name, assets / name)
    head, rest = text.split(BEGIN, 1)
    tail = rest.split(END, 1)[1]
    page.write_text(f"{head}{BEGIN}\n\n{body}\n{END}{tail}")
    return page


# ------------------------------------------------------------------------------------------
# Markdown


def _pm(mean: float, std: float, digits: int) -> str:
    if pd.isna(mean):
        return "–"
    return f"{mean:.{digits}f} ± {std:.{digits}f}" if pd.notna(std) else f"{mean:.{digits}f}"


def table1_beside_paper(table1: pd.DataFrame) -> str:
    """Table 1 with the paper's mean ± sd beside ours; our lowest mean per column in bold."""
    paper = PAPER_TABLE1.set_index(_KEYS)
    lines = [
        "| Configuration | Pass MSE (ours) | Pass MSE (paper) | Churn MSE (ours) "
        "| Churn MSE (paper) |",
        "|---|---|---|---|---|",
    ]
    best = {s: table1[f"{s}_mean"].idxmin() for s in ("pass_mse", "churn_mse")}
    for i, row in table1.iterrows():
        key = (row["predictor"], row["agent"], row["feature_set"])
        cells = [_label(row)]
        for score, digits in (("pass_mse", 5), ("churn_mse", 6)):
            ours = _pm(row[f"{score}_mean"], row[f"{score}_std"], digits)
            cells.append(f"**{ours}**" if best[score] == i else ours)
            if key in paper.index:
                p = paper.loc[key]
                cells.append(_pm(p[f"{score}_mean"], p[f"{score}_std"], 5))
            else:
                cells.append("not in the paper")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _figure2_summary(correlation: pd.DataFrame) -> str:
    lines = [
        "| Feature | ρ, all runs (ours) | ρ, all runs (paper) | best-run % with the highest ρ "
        "(ours) | chosen by the paper |",
        "|---|---|---|---|---|",
    ]
    for feature, (rho_paper, pct_paper) in PAPER_FIGURE2.items():
        rows = correlation[correlation["feature"] == feature]
        at_all = rows.loc[rows["best_run_pct"] == rows["best_run_pct"].max(), "spearman_rho"]
        rho = float(at_all.iloc[0]) if len(at_all) else float("nan")
        best = (
            f"{rows.loc[rows['spearman_rho'].idxmax(), 'best_run_pct']:g} %"
            if rows["spearman_rho"].notna().any()
            else "–"
        )
        lines.append(f"| `{feature}` | {rho:.2f} | {rho_paper:.2f} | {best} | {pct_paper:g} % |")
    return "\n".join(lines) + "\n"


def _table2_paper_means() -> str:
    from ..studies.table2 import LABELS

    lines = [
        "| Method | pass rate | moves-left ratio | cleared goals |",
        "|---|---|---|---|",
    ]
    for method, values in PAPER_TABLE2.items():
        means = [sum(v) / len(v) for v in values]
        lines.append(f"| {LABELS[method]} | " + " | ".join(f"{m:.3f}" for m in means) + " |")
    return "\n".join(lines) + "\n"


def _shown(folder: Path) -> str:
    """The folder as the reader should see it: relative to the checkout or working folder."""
    folder = folder.resolve()
    for root in (BUNDLED.parents[2], Path.cwd()):
        if folder.is_relative_to(root):
            return str(folder.relative_to(root)) or "."
    return str(folder)


def _header(result: ReproductionResult, command: str | None, wall_s: float | None) -> list[str]:
    s = result.settings
    bundled = result.tables.folder.resolve() == BUNDLED
    what = (
        "the bundled virtual-human benchmark, not human data: the paper's numbers come from "
        "the real game's telemetry, ours from simulated players, so compare directions and "
        "orders of magnitude, not digits"
        if bundled
        else "a benchmark folder"
    )
    bayes = (
        "Bayesian model skipped."
        if s.skip_bayesian
        else f"Bayesian model on {s.bayesian_agent} features "
        f"({', '.join(s.bayesian_feature_sets)}), NUTS {s.sampler.chains} chains × "
        f"({s.sampler.warmup} warm-up + {s.sampler.draws} draws), type grid "
        f"{s.grid.describe()}."
    )
    n_fits = result.fits_run + result.fits_reused
    return [
        f"Computed by `{command or 'sbi-churn reproduce'}` from `{_shown(result.tables.folder)}` "
        f"({len(result.tables.human)} levels with telemetry), {what}.",
        "",
        f"Settings: {s.folds}-fold cross-validation over levels (seed {s.seed}); extended "
        f"predictor averaged over {s.extended_seeds} optimiser seeds per fold "
        f"({s.extended_players} simulated players, {s.extended_evaluations} evaluations); " + bayes,
        f"{n_fits} fits ({result.fits_run} run by this call, {result.fits_reused} reused from "
        "its cache)" + (f"; this call's wall time {wall_s:.0f} s." if wall_s is not None else "."),
    ]


def render_report(
    result: ReproductionResult,
    *,
    link: Callable[[str], str] = str,
    command: str | None = None,
    wall_s: float | None = None,
) -> str:
    """The report's Markdown body (sections at ``##``); ``link`` maps a file name to its URL."""
    from ..studies.evaluation import table1_markdown

    t1 = result.table1
    lines = [
        *_header(result, command, wall_s),
        "",
        *[f"- {note}" for note in result.notes],
        "",
        "## Which of the paper's findings hold here",
        "",
        "Computed from the tables below (differences are fold-paired means ± their standard "
        "error over folds; a difference within about two standard errors is not clear).",
        "",
        "| Finding | Here | Evidence |",
        "|---|---|---|",
        *[f"| {f.claim} | **{f.verdict}** | {f.evidence} |" for f in result.findings],
        "",
        "## Table 1: prediction errors",
        "",
        "Mean ± sd over folds of the per-level squared error of pass and churn rates "
        "(the paper: best pass MSE 0.01419 for Extended-MCTS-F3P; churn MSE 0.00007–0.00014). "
        "DRL is the PPO agent, MCTS is DRL-Myopic MCTS; MCTS-F3P takes its two best-run "
        "features from the DRL runs, as in the paper.",
        "",
        table1_beside_paper(t1),
        f"All scores: [table1.csv]({link('table1.csv')}) · per fold: "
        f"[folds.csv]({link('folds.csv')}) · the paper's: "
        f"[table1_paper.csv]({link('table1_paper.csv')}) · held-out predictions: "
        f"[predictions.csv]({link('predictions.csv')})",
        "",
    ]
    bayes = t1[t1["predictor"] == "bayesian"]
    if len(bayes):
        lines += [
            "### The Bayesian model's intervals (not in the paper)",
            "",
            "Coverage: share of held-out levels whose rate lies inside the central 50 % / 90 % "
            "posterior predictive interval (nominal 0.5 / 0.9). CRPS: lower is better; for a "
            "point forecast it is the absolute error.",
            "",
            table1_markdown(bayes.drop(columns=[c for c in bayes if "_mse_" in c]), digits=4),
        ]
    lines += [
        "## Figure 2: best-run features",
        "",
        f"![Figure 2]({link('fig2_correlation.png')})",
        "",
        _figure2_summary(result.correlation),
        f"Curve: [fig2_correlation.csv]({link('fig2_correlation.csv')})",
        "",
        "## Figure 3: errors per fold",
        "",
        "Blue: the paper's original configurations (Baseline-DRL-F16, Extended-DRL-F16).",
        "",
        f"![Figure 3]({link('fig3_mse_boxplots.png')})",
        "",
        "## Figures 4–5: human and predicted rates",
        "",
        "Churn against pass rate over four groups of consecutive levels (held-out predictions "
        "of the cross-validation, each level predicted once):",
        "",
        f"![Figures 4-5]({link('fig4_5_pass_vs_churn.png')})",
        "",
    ]
    for label, role in _chosen(result).items():
        name = f"predicted_vs_human_{label}.png"
        lines += [
            f"Predicted against human, {label} ({role}):",
            "",
            f"![{label}]({link(name)})",
            "",
        ]
    lines += ["## Table 2: the hardest levels", ""]
    if result.table2_markdown is None:
        missing = [n for n in result.notes if n.startswith("Table 2 is missing")]
        lines += [missing[0] if missing else "Table 2 is missing.", ""]
    else:
        lines += [
            result.table2_markdown,
            f"Table: [table2.csv]({link('table2.csv')}). The paper's means over its five "
            "hardest levels, for comparison:",
            "",
            _table2_paper_means(),
        ]
    return "\n".join(lines)
