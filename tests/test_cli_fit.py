"""`sbi-churn fit`, `predict` and `diagnose` end to end on a small simulated sequence."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from tiny_fits import N_LEVELS, N_TELEMETRY, tiny_fit

from sbi_churn.cli import main
from sbi_churn.inference import arviz_compat as azc


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    root = tmp_path_factory.mktemp("cli_fit")
    features, result = tiny_fit(root, chains=2, draws=40, grid=(6, 12))
    return root, features, result


def test_fit_writes_posterior_tables_diagnostics_plots_and_a_linking_report(fitted):
    root, _, _ = fitted
    out = root / "fit"
    assert "type grid 6 skills x 13 attempts (13 entries)" in (out / "report.md").read_text()
    for name in (
        "posterior.nc",
        "model.json",
        "predictions.csv",
        "retention.csv",
        "diagnostics.md",
        "trace_rank.png",
        "ppc_levels.png",
        "retention.png",
    ):
        assert (out / name).is_file(), name
        assert f"({name})" in (out / "report.md").read_text()


def test_fit_posterior_has_every_arviz_group_over_levels(fitted):
    root, _, _ = fitted
    obj = azc.load(root / "fit" / "posterior.nc")
    assert set(azc.GROUPS) <= set(azc.groups(obj))
    post = azc.group(obj, "posterior")
    assert post.sizes["chain"] == 2 and post.sizes["draw"] == 40
    np.testing.assert_array_equal(post["level"].values, np.arange(1, N_LEVELS + 1))
    ll = azc.group(obj, "log_likelihood")
    assert ll["pass_rate_obs"].dims == ("chain", "draw", "observed_level")
    assert ll.sizes["observed_level"] == N_TELEMETRY
    assert azc.group(obj, "posterior_predictive")["pass_rate"].sizes["level"] == N_LEVELS


def test_fit_predictions_have_intervals_for_every_level(fitted):
    root, _, _ = fitted
    table = pd.read_csv(root / "fit" / "predictions.csv")
    assert table["level"].tolist() == list(range(1, N_LEVELS + 1))
    for rate in ("pass_rate", "churn_rate"):
        assert (table[f"{rate}_lo"] <= table[rate]).all()
        assert (table[rate] <= table[f"{rate}_hi"]).all()


def test_fit_warns_in_plain_words_when_diagnostics_are_off(fitted):
    _, _, result = fitted
    # 2 chains x 40 draws cannot reach a bulk ESS of 400.
    assert "Warning: Bulk ESS is below 400" in result.output
    assert "Run more draws (--draws)" in result.output


def test_predict_reuses_the_fit_and_predicts_appended_levels(fitted):
    root, features, _ = fitted
    from sbi_churn.tables.io import write_table

    extra = features.iloc[[2, 5]].assign(level=[N_LEVELS + 1, N_LEVELS + 2])
    write_table(pd.concat([features, extra]), root / "longer.csv")
    args = ["predict", "--posterior", str(root / "fit"), "--features", str(root / "longer.csv")]
    result = CliRunner().invoke(main, [*args, "--out", str(root / "pred")])
    assert result.exit_code == 0, result.output
    assert "2 new" in result.output
    table = pd.read_csv(root / "pred" / "predictions.csv")
    assert len(table) == N_LEVELS + 2
    assert table[["pass_rate_lo", "pass_rate_hi"]].notna().all().all()
    assert (root / "pred" / "report.md").is_file()


def test_predict_on_the_fitted_sequence_matches_the_fit(fitted):
    root, _, _ = fitted
    args = ["predict", "--posterior", str(root / "fit"), "--features", str(root / "features.csv")]
    result = CliRunner().invoke(main, [*args, "--out", str(root / "same")])
    assert result.exit_code == 0, result.output
    pd.testing.assert_frame_equal(
        pd.read_csv(root / "same" / "predictions.csv"),
        pd.read_csv(root / "fit" / "predictions.csv"),
    )


def test_diagnose_prints_the_report_and_strict_fails_on_warnings(fitted):
    root, _, _ = fitted
    result = CliRunner().invoke(main, ["diagnose", str(root / "fit" / "posterior.nc")])
    assert result.exit_code == 0, result.output
    assert "# Posterior diagnostics" in result.output and "## PSIS-LOO" not in result.output
    assert "PSIS-LOO: not run" in result.output
    with_loo = CliRunner().invoke(main, ["diagnose", str(root / "fit"), "--loo"])
    assert with_loo.exit_code == 0 and "## PSIS-LOO" in with_loo.output
    strict = CliRunner().invoke(main, ["diagnose", str(root / "fit"), "--strict"])
    assert strict.exit_code == 1


def test_diagnose_and_predict_name_a_missing_posterior(tmp_path):
    result = CliRunner().invoke(main, ["diagnose", str(tmp_path / "none.nc")])
    assert result.exit_code != 0 and "no such posterior file" in result.output
    assert "Traceback" not in result.output
    (tmp_path / "f.csv").write_text("level,a\n1,0.5\n")
    args = ["predict", "--posterior", str(tmp_path), "--features", str(tmp_path / "f.csv")]
    result = CliRunner().invoke(main, [*args, "--out", str(tmp_path / "o")])
    assert result.exit_code != 0 and "not a stored model" in result.output


def test_predict_takes_exactly_one_of_features_and_runs(tmp_path):
    base = ["predict", "--posterior", str(tmp_path), "--out", str(tmp_path / "o")]
    neither = CliRunner().invoke(main, base)
    assert neither.exit_code != 0 and "exactly one of --features and --runs" in neither.output
    (tmp_path / "runs.csv").write_text("level\n1\n")
    no_agent = CliRunner().invoke(main, [*base, "--runs", str(tmp_path / "runs.csv")])
    assert no_agent.exit_code != 0 and "--runs needs --agent and --set" in no_agent.output


def test_predict_reviews_the_levels_without_telemetry_and_writes_an_html_report(fitted):
    root, features, _ = fitted
    from sbi_churn.tables.io import write_table

    extra = features.iloc[[4]].assign(level=N_LEVELS + 1)
    write_table(pd.concat([features, extra]), root / "plus_one.csv")
    args = ["predict", "--posterior", str(root / "fit"), "--features", str(root / "plus_one.csv")]
    result = CliRunner().invoke(
        main, [*args, "--out", str(root / "review"), "--pass-threshold", "0.3"]
    )
    assert result.exit_code == 0, result.output
    review = pd.read_csv(root / "review" / "levels_to_review.csv")
    # Levels 9-10 have no telemetry in the fit; level 11 is appended.
    assert sorted(review["level"]) == [N_TELEMETRY + 1, N_LEVELS, N_LEVELS + 1]
    assert {"baseline_churn_high", "baseline_pass_low"} <= set(review.columns)
    report = (root / "review" / "report.md").read_text()
    assert "pass rate below 0.30" in report and "## Levels to review" in report
    assert 'id="verdict"' in (root / "review" / "report.html").read_text()


WHATIF_EDITS = [
    ("--remove", "3"),
    ("--move", "7:1"),
    ("--insert", "5:2"),
    ("--set-features", "9:1"),
]


def test_whatif_prints_the_change_and_matches_the_python_call(fitted):
    from sbi_churn.inference.model_store import load_model
    from sbi_churn.tables.io import read_features

    root, _, _ = fitted
    args = ["whatif", "--posterior", str(root / "fit"), "--out", str(root / "whatif")]
    result = CliRunner().invoke(main, [*args, *(part for edit in WHATIF_EDITS for part in edit)])
    assert result.exit_code == 0, result.output
    assert "Still playing after the last level: change" in result.output
    assert (root / "whatif" / "whatif.png").is_file()
    features = read_features(root / "fit" / "features.csv")
    row = features.set_index("level")
    edits = [
        {"set_features": row.loc[1].to_dict(), "level": 9},
        {"remove": 3},
        {"reorder": [7, 1, 2, 4, 5, 6, 8, 9, 10]},
        {"insert": row.loc[2].to_dict(), "after": 5},
    ]
    expected = load_model(root / "fit").what_if(features, edits, interval=0.9)
    written = pd.read_csv(root / "whatif" / "whatif.csv").set_index("level")
    pd.testing.assert_frame_equal(written, expected, check_dtype=False, atol=1e-12)
    mean, lo, hi = expected.attrs["final_retention_change"]
    assert f"change {mean:+.4f} [{lo:+.4f}, {hi:+.4f}]" in result.output
    assert list(written["source_level"].iloc[:2]) == [7, 1]


@pytest.mark.parametrize(
    ("edits", "message"),
    [
        (["--remove", "42"], "--remove 42: there is no level 42 (the sequence has levels 1-10)"),
        (["--move", "2:1", "--move", "5:1"], "position 1 is already taken by level 2"),
        (["--move", "2:10", "--remove", "4"], "position 10 is outside 1-9"),
        (["--remove", "4", "--move", "4:1"], "level 4 is already edited by --remove 4"),
        (["--insert", "3"], "--insert 3: expected two values separated by ':'"),
        ([], "no edit given"),
    ],
)
def test_whatif_refuses_a_bad_edit_in_one_line(fitted, edits, message):
    root, _, _ = fitted
    args = ["whatif", "--posterior", str(root / "fit"), "--out", str(root / "bad"), *edits]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 1
    assert result.output.startswith("Error: ") and message in result.output
    assert result.output.count("\n") == 1
