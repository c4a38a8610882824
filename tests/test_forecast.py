"""The main job: fit on released levels, forecast later ones, score them against the truth.

One small fit serves every test (JAX compilation dominates a tiny fit's cost).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from sbi_churn.cli import main
from sbi_churn.population.bayes_model import simulate_dataset
from sbi_churn.studies.forecast import forecast_new_levels
from sbi_churn.tables.errors import SbiChurnError
from sbi_churn.tables.io import write_table
from sbi_churn.worlds.synthetic import simulate_study

N_LEVELS, CUT = 16, 12


@pytest.fixture(scope="module")
def job(tmp_path_factory):
    folder = tmp_path_factory.mktemp("forecast")
    study = simulate_study(n_levels=N_LEVELS, n_players=3000, seed=2)
    write_table(study.runs, folder / "runs.parquet")
    write_table(study.human, folder / "human.csv")
    out = folder / "out"
    args = [
        "forecast",
        "--runs",
        str(folder / "runs.parquet"),
        "--human",
        str(folder / "human.csv"),
        "--last-fit-level",
        str(CUT),
        "--chains",
        "1",
        "--warmup",
        "100",
        "--draws",
        "100",
        "--compare",
        "baseline",
        "--out",
        str(out),
    ]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    return result.output, out, study.human


def test_the_job_writes_a_report_linking_every_output(job):
    output, out, _ = job
    assert "held-back scores" in output and "| bayesian |" in output
    assert "| baseline |" in output
    report = (out / "report.md").read_text()
    for name in (
        "report.md",
        "predictions.csv",
        "scores.csv",
        "forecast.png",
        "posterior.nc",
        "diagnostics.md",
        "retention.csv",
        "features.csv",
    ):
        assert (out / name).is_file(), name
        if name != "report.md":
            assert name in report, name


def test_every_level_is_predicted_with_its_role_and_truth(job):
    _, out, human = job
    table = pd.read_csv(out / "predictions.csv").set_index("level")
    assert table.index.tolist() == list(range(1, N_LEVELS + 1))
    assert set(table.loc[table.index <= CUT, "role"]) == {"fit"}
    assert set(table.loc[table.index > CUT, "role"]) == {"held back"}
    truth = human.set_index("level")["churn_rate"]
    np.testing.assert_allclose(table["churn_rate_human"], truth.reindex(table.index))
    assert (table["pass_rate_lo"] <= table["pass_rate_hi"]).all()


def test_scores_are_computed_on_the_held_back_levels_only(job):
    _, out, human = job
    table = pd.read_csv(out / "predictions.csv").set_index("level")
    held = human[human["level"] > CUT].set_index("level")
    scores = pd.read_csv(out / "scores.csv").set_index("predictor")
    assert scores.index.tolist() == ["bayesian", "baseline"]
    predicted = table.loc[held.index]
    expected = float(((predicted["pass_rate"] - held["pass_rate"]) ** 2).mean())
    assert scores.loc["bayesian", "pass_mse"] == pytest.approx(expected)
    assert scores.loc["bayesian", "levels"] == len(held)
    inside = (held["churn_rate"] >= predicted["churn_rate_lo"]) & (
        held["churn_rate"] <= predicted["churn_rate_hi"]
    )
    assert scores.loc["bayesian", "churn_cov90"] == pytest.approx(inside.mean())
    assert np.isnan(scores.loc["baseline", "churn_cov90"])
    # The one scorer gives the forecast the draw scores cross-validation has.
    assert scores.loc["bayesian", ["pass_cov50", "pass_crps"]].notna().all()
    assert (scores["fit_s"] > 0).all()  # each predictor's fit time is reported


def test_a_cut_outside_the_telemetry_is_a_clear_error():
    features, human, _ = simulate_dataset(8, 2, seed=1)
    with pytest.raises(SbiChurnError, match="leaves 8 levels to fit and 0 to check"):
        forecast_new_levels(features, human, last_fit_level=8, compare={})


def test_an_unknown_comparison_predictor_is_named(tmp_path):
    result = CliRunner().invoke(
        main, ["forecast", "--compare", "ridge", "--runs", str(tmp_path / "runs.csv")]
    )
    assert result.exit_code != 0
    assert "unknown predictor 'ridge'" in result.output


def test_the_job_lists_the_new_levels_to_review_in_csv_markdown_and_html(job):
    output, out, human = job
    review = pd.read_csv(out / "levels_to_review.csv")
    assert sorted(review["level"]) == list(range(CUT + 1, N_LEVELS + 1))
    assert list(review["rank"]) == list(range(1, len(review) + 1))
    assert review[["p_churn_high", "p_pass_low"]].stack().between(0, 1).all()
    assert (review["players_lost_lo"] <= review["players_lost_hi"]).all()
    assert {"baseline_churn_high", "baseline_pass_low"} <= set(review.columns)
    report = (out / "report.md").read_text()
    assert "## Levels to review" in report and "report.html" in report
    # The default thresholds come from the fitted levels' telemetry only.
    churn = np.quantile(human.loc[human["level"] <= CUT, "churn_rate"], 0.9)
    assert f"churn above {churn:.2%}" in report
    points = pd.read_csv(out / "point_predictions.csv")
    assert list(points.columns) == ["level", "baseline_pass_rate", "baseline_churn_rate"]
    html = (out / "report.html").read_text()
    assert 'id="review-table"' in html and 'href="levels_to_review.csv"' in html
    assert "new level(s) to review" in output


def test_fit_computes_its_features_from_runs_tables_as_forecast_does(job, tmp_path):
    _, out, _ = job
    folder = out.parent
    args = ["fit", "--runs", str(folder / "runs.parquet"), "--human", str(folder / "human.csv")]
    args += ["--agent", "ppo", "--feature-set", "F3", "--out", str(tmp_path / "fit")]
    args += ["--chains", "1", "--warmup", "10", "--draws", "10", "--grid-skill", "4"]
    result = CliRunner().invoke(main, [*args, "--grid-failures", "6"])
    assert result.exit_code == 0, result.output
    stored = pd.read_csv(tmp_path / "fit" / "features.csv")
    assert len(stored) == N_LEVELS and "pass_mean" in stored.columns
    assert "F3 of ppo from" in (tmp_path / "fit" / "report.md").read_text()
    no_set = [*args[:7], "--out", str(tmp_path / "other")]  # --agent but no --feature-set
    missing = CliRunner().invoke(main, no_set)
    assert missing.exit_code != 0 and "--runs needs --agent and --feature-set" in missing.output


def test_forecast_replaces_its_folder_whole_and_refuses_a_folder_not_its_own(job, tmp_path):
    _, out, _ = job
    folder = out.parent
    other = tmp_path / "notes"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    args = ["forecast", "--runs", str(folder / "runs.parquet")]
    args += ["--human", str(folder / "human.csv"), "--out", str(other)]
    refused = CliRunner().invoke(main, args)
    assert refused.exit_code != 0 and "Error:" in refused.output
    assert sorted(p.name for p in other.iterdir()) == ["notes.txt"]  # nothing written or moved
    # The job's own folder: every output of one run, none left from elsewhere, no temporary.
    names = {p.name for p in out.iterdir()}
    assert {"model.json", "report.md", "report.html", "levels_to_review.csv"} <= names
    assert not [p for p in folder.iterdir() if p.name.startswith(".out.tmp")]
