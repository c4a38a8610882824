"""``sbi-churn reproduce``: the paper's tables, figures and findings from a benchmark folder."""

from __future__ import annotations

import shutil

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

import sbi_churn.studies.evaluation as evaluation
from sbi_churn.cli import main
from sbi_churn.predictors.base import RatePredictor
from sbi_churn.predictors.baseline import BaselinePredictor
from sbi_churn.predictors.extended import ExtendedPredictor
from sbi_churn.reports.reproduction import BEGIN, END, write_outputs
from sbi_churn.studies.paper_findings import findings
from sbi_churn.studies.reproduction import ReproductionSettings, reproduce, reproduction_configs
from sbi_churn.tables.errors import SbiChurnError
from sbi_churn.worlds.synthetic import AgentSpec, simulate_runs, simulate_study

AGENTS = {"ppo": AgentSpec(0.5, 40, 4.0), "mcts-drl-myopic": AgentSpec(1.5, 5)}
HARDEST_AGENTS = {
    "mcts-vanilla": AgentSpec(0.2, 4),
    "mcts-drl": AgentSpec(0.8, 4),
    "mcts-myopic": AgentSpec(0.9, 4),
    "mcts-drl-myopic": AgentSpec(1.5, 4),
    "ppo": AgentSpec(0.5, 20, 4.0),
}
SMALL = ["--folds", "2", "--extended-seeds", "1", "--extended-players", "300"]
SMALL += ["--extended-evaluations", "15"]


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    """A 30-level benchmark folder with every table, Table 2's runs on the 5 hardest levels."""
    folder = tmp_path_factory.mktemp("bench")
    study = simulate_study(30, agents=AGENTS, n_players=2000, seed=3)
    study.human.to_csv(folder / "human.csv", index=False)
    for agent in AGENTS:
        runs = study.runs[study.runs["agent"] == agent]
        runs.to_parquet(folder / f"runs_{agent}.parquet", index=False)
    hardest = study.human.nsmallest(5, "pass_rate")["level"]
    runs = simulate_runs(study.difficulty, HARDEST_AGENTS, seed=4, level_info=study.level_info)
    runs = runs[runs["level"].isin(hardest)].assign(
        fidelity="full", planning_fidelity="planning", iterations=200
    )
    runs["budget_multiplier"] = np.where(runs["agent"] == "ppo", 4.0, 1.0)
    runs.to_parquet(folder / "runs_mcts-hardest.parquet", index=False)
    return folder


@pytest.fixture(scope="module")
def done(bench, tmp_path_factory):
    """One run of the command with the paper's 12 configurations."""
    out = tmp_path_factory.mktemp("out")
    args = ["reproduce", "--benchmark", str(bench), "--out", str(out), "--skip-bayesian"]
    result = CliRunner().invoke(main, args + SMALL)
    assert result.exit_code == 0, result.output
    return out, result.output


def _links(markdown: str) -> list[str]:
    return [part.split(")")[0] for part in markdown.split("](")[1:]]


def _count_fits(monkeypatch) -> list:
    calls = []
    real = evaluation._run_fold

    def counting(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(evaluation, "_run_fold", counting)
    return calls


def test_outputs_exist_and_the_report_links_only_files_that_exist(done):
    out, output = done
    for name in [
        "reproduction.md",
        "table1.csv",
        "table1.md",
        "table1_paper.csv",
        "folds.csv",
        "fig2_correlation.csv",
        "fig2_correlation.png",
        "fig3_mse_boxplots.png",
        "fig4_5_pass_vs_churn.png",
        "table2.csv",
        "table2.md",
        "findings.csv",
    ]:
        assert (out / name).is_file(), name
    report = (out / "reproduction.md").read_text()
    for target in _links(report):
        assert (out / target).is_file(), target
    table1 = pd.read_csv(out / "table1.csv")
    assert len(table1) == 12 and set(table1["agent"]) == {"DRL", "MCTS"}
    assert table1["n_folds"].eq(2).all()
    assert "Extended-MCTS-F3P" in report and "0.01419 ± 0.00216" in report
    assert "24 fits run, 0 reused" in output


def test_rerun_skips_finished_fits_and_redoes_only_a_deleted_one(
    done, bench, tmp_path, monkeypatch
):
    out = tmp_path / "out"
    shutil.copytree(done[0], out)
    folder = tmp_path / "bench"
    shutil.copytree(bench, folder)
    (folder / "runs_mcts-hardest.parquet").unlink()
    calls = _count_fits(monkeypatch)
    args = ["reproduce", "--benchmark", str(folder), "--out", str(out), "--skip-bayesian"]
    result = CliRunner().invoke(main, args + SMALL)
    assert result.exit_code == 0, result.output
    assert len(calls) == 0
    assert "Table 2 is missing" in (out / "reproduction.md").read_text()
    next(iter(sorted((out / "cache").glob("extended-*/*.json")))).unlink()
    result = CliRunner().invoke(main, args + SMALL)
    assert result.exit_code == 0, result.output
    assert len(calls) == 1 and "1 fits run, 23 reused" in result.output


def test_a_missing_table_is_one_line_naming_the_command_that_makes_it(bench, tmp_path):
    folder = tmp_path / "bench"
    shutil.copytree(bench, folder)
    (folder / "runs_ppo.parquet").unlink()
    args = ["reproduce", "--benchmark", str(folder), "--out", str(tmp_path / "o")]
    result = CliRunner().invoke(main, [*args, "--skip-bayesian"])
    assert result.exit_code == 1
    assert "Traceback" not in result.output and len(result.output.strip().splitlines()) == 1
    assert "no runs_ppo.parquet" in result.output
    assert "sbi-churn playtest --agent ppo" in result.output


def _folds(f3p_gain: float, churn_gain: float) -> pd.DataFrame:
    """Per-fold scores with F3P better by ``f3p_gain`` and extended churn by ``churn_gain``."""
    rng = np.random.default_rng(0)
    rows = []
    settings = ReproductionSettings(skip_bayesian=True)
    for agent, fs, predictor in reproduction_configs(settings):
        for fold in range(5):
            rows.append(
                {
                    "predictor": predictor,
                    "agent": {"ppo": "DRL", "mcts-drl-myopic": "MCTS"}[agent],
                    "feature_set": fs,
                    "fold": fold,
                    "pass_mse": 0.02
                    - f3p_gain * (fs == "F3P") * (1 + (agent != "ppo") + (predictor == "extended"))
                    + 1e-5 * rng.standard_normal(),
                    "churn_mse": 1e-4 - churn_gain * (predictor == "extended"),
                }
            )
    return pd.DataFrame(rows)


def test_findings_are_computed_from_the_scores():
    table2 = pd.DataFrame(
        {
            "agent": ["mcts-drl-myopic", "ppo"],
            "level": [7, 7],
            "pass_rate": [0.6, 0.1],
            "moves_left_ratio": [0.05, 0.0],
            "goals_cleared_pct": [0.8, 0.3],
        }
    )
    good = findings(_folds(0.004, 3e-5), table2)
    assert [f.verdict for f in good] == ["holds"] * 4
    bad = findings(_folds(-0.004, -3e-5), table2.assign(agent=["ppo", "mcts-drl-myopic"]))
    assert [f.verdict for f in bad] == ["does not hold"] * 4
    assert findings(_folds(0.004, 3e-5))[3].verdict == "not computed"


def test_findings_section_of_the_report_matches_the_computed_verdicts(done):
    out, _ = done
    report = (out / "reproduction.md").read_text()
    table = pd.read_csv(out / "findings.csv")
    assert len(table) == 4 and set(table["verdict"]) <= {"holds", "partly", "does not hold"}
    section = report.split("## Which of the paper's findings hold here")[1].split("\n## ")[0]
    for claim, verdict in zip(table["claim"], table["verdict"], strict=True):
        assert f"| {claim} | **{verdict}** |" in section


class DrawsPredictor(RatePredictor):
    """Baseline means with normal draws: the Bayesian model's interface, at no MCMC cost."""

    def __init__(self, spread: float = 0.05, n_draws: int = 200) -> None:
        self.spread = spread
        self.n_draws = n_draws

    def _fit(self, features, human):
        self.base_ = BaselinePredictor(clip=False).fit(features.reset_index(), human.reset_index())

    supports_draws = True

    def _predict_draws(self, features):
        mean = self.base_.predict(features.reset_index())
        rng = np.random.default_rng(0)
        return {
            r: mean[r].to_numpy() + self.spread * rng.standard_normal((self.n_draws, len(mean)))
            for r in ("pass_rate", "churn_rate")
        }

    def _predict(self, features, interval):
        draws = self._predict_draws(features)
        table = self.base_.predict(features.reset_index())[["pass_rate", "churn_rate"]]
        for rate, d in draws.items():
            table[f"{rate}_lo"], table[f"{rate}_hi"] = np.quantile(
                d, [(1 - interval) / 2, (1 + interval) / 2], axis=0
            )
        return table


def test_bayesian_rows_get_coverage_crps_and_fill_a_docs_page(done, bench, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(done[0], out)
    settings = ReproductionSettings(
        folds=2, extended_seeds=1, extended_players=300, extended_evaluations=15
    )
    predictors = {
        "baseline": BaselinePredictor(),
        "extended": ExtendedPredictor(n_seeds=1, n_players_fit=300, max_evaluations=15),
        "bayesian": DrawsPredictor(),
    }
    result = reproduce(bench, out, settings, predictors=predictors, progress=False)
    assert (result.fits_run, result.fits_reused) == (6, 24)
    bayes = result.table1[result.table1["predictor"] == "bayesian"]
    assert list(bayes["feature_set"]) == ["F16", "F3", "F3P"]
    assert bayes[["pass_cov90_mean", "churn_crps_mean"]].notna().all().all()
    page = tmp_path / "docs" / "results.md"
    page.parent.mkdir()
    page.write_text(f"# Results\n\nHow to run.\n\n{BEGIN}\nstale text\n{END}\n\nAfter.\n")
    write_outputs(result, out, docs_page=page)
    text = page.read_text()
    assert text.startswith("# Results\n\nHow to run.") and text.endswith(f"{END}\n\nAfter.\n")
    assert "stale text" not in text and "90 % coverage" in text
    assert "(results/fig3_mse_boxplots.png)" in text
    assets = sorted(p.name for p in (tmp_path / "docs" / "results").iterdir())
    assert "fig3_mse_boxplots.png" in assets and "table1.csv" in assets
    assert {f"(results/{name})" for name in assets} <= {f"({t})" for t in _links(text)}


def test_a_docs_page_without_markers_is_refused_before_any_fit(bench, tmp_path):
    page = tmp_path / "page.md"
    page.write_text("# Results\n")
    args = ["reproduce", "--benchmark", str(bench), "--out", str(tmp_path / "o")]
    result = CliRunner().invoke(main, [*args, "--docs-page", str(page)])
    assert result.exit_code == 1 and "reproduce:begin" in result.output
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_the_real_bayesian_model_runs_with_tiny_nuts_settings(bench, tmp_path):
    args = ["reproduce", "--benchmark", str(bench), "--out", str(tmp_path), *SMALL]
    tiny = ["--chains", "1", "--warmup", "20", "--draws", "20", "--grid-skill", "6"]
    result = CliRunner().invoke(main, args + tiny + ["--grid-failures", "10"])
    assert result.exit_code == 0, result.output
    table1 = pd.read_csv(tmp_path / "table1.csv")
    assert (table1["predictor"] == "bayesian").sum() == 3


def test_bayesian_feature_sets_choose_the_bayesian_rows_and_a_wrong_name_is_refused():
    paper = reproduction_configs(ReproductionSettings(skip_bayesian=True))
    chosen = reproduction_configs(ReproductionSettings(bayesian_feature_sets=("F3P",)))
    assert chosen == [*paper, ("mcts-drl-myopic", "F3P", "bayesian")]
    with pytest.raises(SbiChurnError, match="F17"):
        reproduction_configs(ReproductionSettings(bayesian_feature_sets=("F3P", "F17")))
