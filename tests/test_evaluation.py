"""The evaluation harness: one loop over a grid, CV and future splits, scores, resumable cache."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from sbi_churn.features import compute_feature_tables
from sbi_churn.predictors.base import RatePredictor
from sbi_churn.predictors.baseline import BaselinePredictor
from sbi_churn.predictors.extended import ExtendedPredictor
from sbi_churn.studies.evaluation import (
    crps_from_draws,
    evaluate,
    future_split,
    kfold_splits,
    table1_markdown,
)
from sbi_churn.worlds.synthetic import AgentSpec, simulate_study

AGENTS = {
    "ppo": AgentSpec(skill=0.5, runs=60, budget_factor=4.0),
    "mcts-drl-myopic": AgentSpec(skill=1.5, runs=8),
}


@pytest.fixture(scope="module")
def study():
    study = simulate_study(24, agents=AGENTS, n_players=3000, seed=2)
    features = compute_feature_tables(study.runs, feature_sets=("F3", "F3P"))
    return study, features


class DrawsPredictor(RatePredictor):
    """A probabilistic predictor with the Bayesian model's interface: normal noise around OLS."""

    def __init__(self, spread: float = 0.05, n_draws: int = 400, seed: int = 0) -> None:
        self.spread = spread
        self.n_draws = n_draws
        self.seed = seed

    def _fit(self, features, human):
        self.fitted_levels_ = list(human.index)
        self.base_ = BaselinePredictor(clip=False).fit(features.reset_index(), human.reset_index())

    supports_draws = True

    def _predict_draws(self, features):
        mean = self.base_.predict(features.reset_index())
        rng = np.random.default_rng(self.seed)
        return {
            rate: mean[rate].to_numpy()
            + self.spread * rng.standard_normal((self.n_draws, len(mean)))
            for rate in ("pass_rate", "churn_rate")
        }

    def _predict(self, features, interval):
        table = self.base_.predict(features.reset_index())[["pass_rate", "churn_rate"]]
        for rate, d in self._predict_draws(features).items():
            table[f"{rate}_lo"], table[f"{rate}_hi"] = np.quantile(
                d, [(1 - interval) / 2, (1 + interval) / 2], axis=0
            )
        return table


PREDICTORS = {
    "baseline": BaselinePredictor(),
    "extended": ExtendedPredictor(
        n_seeds=1, n_players_fit=300, max_evaluations=12, n_players_predict=1000
    ),
    "draws": DrawsPredictor(),
}


def test_one_loop_scores_every_configuration_on_every_fold(study):
    s, features = study
    # Every (agent, features) with the fast predictors, the extended one on one of them.
    configs = [(a, fs, p) for (a, fs) in features for p in ("baseline", "draws")]
    configs.append(("mcts-drl-myopic", "F3P", "extended"))
    result = evaluate(features, s.human, PREDICTORS, configs, n_splits=5, seed=0)
    assert len(result.folds) == len(configs) * 5
    # Each telemetry level is held out exactly once per configuration.
    counts = result.predictions.groupby(["agent", "feature_set", "predictor", "level"]).size()
    assert (counts == 1).all() and len(counts) == len(configs) * 24
    table = result.table1()
    assert len(table) == len(configs)
    row = table[(table["predictor"] == "baseline") & (table["feature_set"] == "F3")].iloc[0]
    folds = result.folds[(result.folds["predictor"] == "baseline")]
    folds = folds[(folds["feature_set"] == "F3") & (folds["agent"] == row["agent"])]
    assert row["pass_mse_mean"] == pytest.approx(folds["pass_mse"].mean())
    assert row["pass_mse_std"] == pytest.approx(folds["pass_mse"].std(ddof=1))
    # Coverage and CRPS only for the predictor with draws.
    assert table.loc[table["predictor"] == "draws", "pass_cov90_mean"].notna().all()
    assert table.loc[table["predictor"] != "draws", "pass_cov90_mean"].isna().all()
    markdown = table1_markdown(table)
    assert markdown.count("\n") == 2 + len(table)
    assert "Pass rate MSE" in markdown and "μ=" in markdown and "**" in markdown


def test_predictors_are_fitted_only_on_training_levels(study):
    s, features = study
    spy = DrawsPredictor()
    seen = []

    def factory():
        model = DrawsPredictor()
        original = model._fit

        def recording_fit(f, h):
            original(f, h)
            seen.append(set(h.index))

        model._fit = recording_fit
        return model

    result = evaluate(
        {("ppo", "F3"): features[("ppo", "F3")]}, s.human, {"spy": factory}, n_splits=4
    )
    assert spy.get_params()["spread"] == 0.05
    held_out = result.predictions.groupby("fold")["level"].apply(set)
    for k, train in enumerate(seen):
        assert not (train & held_out[k])
        assert train | held_out[k] == set(range(1, 25))


def test_future_split_fits_the_first_levels_and_predicts_the_rest(study):
    s, features = study
    assert [t.tolist() for t in future_split(np.arange(1, 169), 168)[0]][1][0] == 135
    result = evaluate(features, s.human, {"baseline": BaselinePredictor()}, split="future")
    cut = round(134 / 168 * 24)
    assert set(result.predictions["level"]) == set(range(cut + 1, 25))
    assert (result.folds["fold"] == 0).all()


def test_finished_folds_are_cached_and_reused(study, tmp_path):
    s, features = study
    grid = {("ppo", "F3"): features[("ppo", "F3")]}
    first = evaluate(grid, s.human, {"draws": DrawsPredictor()}, cache_dir=tmp_path)
    assert len(list(tmp_path.rglob("*.json"))) == 5

    def must_not_fit():
        raise AssertionError("a cached fold was recomputed")

    class Cached(DrawsPredictor):
        def _fit(self, features, human):
            must_not_fit()

    # Same class name and parameters -> same cache keys: nothing is refitted.
    Cached.__qualname__ = DrawsPredictor.__qualname__
    second = evaluate(grid, s.human, {"draws": Cached()}, cache_dir=tmp_path)
    pd.testing.assert_frame_equal(first.folds, second.folds)
    pd.testing.assert_frame_equal(first.predictions, second.predictions)
    # A different parameter is a different configuration: computed afresh.
    evaluate(grid, s.human, {"draws": DrawsPredictor(spread=0.1)}, cache_dir=tmp_path)
    assert len(list(tmp_path.rglob("*.json"))) == 10


def test_crps_of_normal_draws_matches_the_closed_form():
    rng = np.random.default_rng(0)
    y = np.array([0.0, 0.5, 2.0])
    draws = rng.standard_normal((20_000, 3))
    z = y
    exact = z * (2 * stats.norm.cdf(z) - 1) + 2 * stats.norm.pdf(z) - 1 / np.sqrt(np.pi)
    np.testing.assert_allclose(crps_from_draws(draws, y), exact, atol=0.01)
    # A point forecast's CRPS is its absolute error.
    np.testing.assert_allclose(crps_from_draws(np.full((1, 3), 1.0), y), np.abs(y - 1.0))


def test_kfold_splits_partition_the_levels_reproducibly():
    splits = kfold_splits(np.arange(1, 31), 5, seed=3)
    assert sorted(np.concatenate([test for _, test in splits]).tolist()) == list(range(1, 31))
    again = kfold_splits(np.arange(1, 31), 5, seed=3)
    assert all(np.array_equal(a[1], b[1]) for a, b in zip(splits, again, strict=True))
    with pytest.raises(ValueError, match="cannot make 5 folds"):
        kfold_splits([1, 2, 3], 5)


def test_plots_write_png_files(study, tmp_path):
    from sbi_churn.plots.evaluation import (
        plot_human_vs_predicted,
        plot_mse_boxplots,
        plot_pass_churn_scatter,
    )

    s, features = study
    result = evaluate(features, s.human, {"draws": DrawsPredictor()})
    one = result.predictions[result.predictions["agent"] == "ppo"]
    one = one[one["feature_set"] == "F3"]
    plot_mse_boxplots(result.folds, tmp_path / "fig3.png")
    plot_pass_churn_scatter({"Human": s.human, "Draws": one}, tmp_path / "fig4.png")
    plot_human_vs_predicted(one, tmp_path / "fig5.png", title="Draws-ppo-F3")
    for name in ("fig3.png", "fig4.png", "fig5.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _evaluate_args(folder) -> list[str]:
    """``sbi-churn evaluate`` of the runs.csv and human.csv in ``folder``."""
    return ["evaluate", "--runs", str(folder / "runs.csv"), "--human", str(folder / "human.csv")]


def test_cli_features_and_evaluate_write_tables_plots_and_reports(study, tmp_path):
    from click.testing import CliRunner

    from sbi_churn.cli import main
    from sbi_churn.tables.io import write_table

    s, _ = study
    write_table(s.runs, tmp_path / "runs.csv")
    write_table(s.human, tmp_path / "human.csv")
    runner = CliRunner()
    out = tmp_path / "features"
    args = ["features", str(tmp_path / "runs.csv"), "--out", str(out), "--set", "F3P"]
    result = runner.invoke(main, [*args, "--human", str(tmp_path / "human.csv")])
    assert result.exit_code == 0, result.output
    assert (out / "features_mcts-drl-myopic_F3P.csv").is_file()
    assert (out / "best_run_correlation.png").is_file()
    assert "features_ppo_F3P.csv" in (out / "features.md").read_text()

    out = tmp_path / "evaluation"
    args = _evaluate_args(tmp_path)
    args += ["--out", str(out), "--set", "F3", "--predictor", "baseline", "--split", "both"]
    result = runner.invoke(main, args)
    assert result.exit_code == 0, result.output
    for name in ("table1.md", "table1.csv", "folds.csv", "fig3_mse_boxplots.png"):
        assert (out / "cv" / name).is_file() and (out / "future" / name).is_file()
    report = (out / "report.md").read_text()
    assert "Pass rate MSE" in report and "cv/fig3_mse_boxplots.png" in report


def test_cli_evaluate_names_a_human_level_without_runs(study, tmp_path):
    from click.testing import CliRunner

    from sbi_churn.cli import main
    from sbi_churn.tables.io import write_table

    s, _ = study
    write_table(s.runs[s.runs["level"] != 5], tmp_path / "runs.csv")
    write_table(s.human, tmp_path / "human.csv")
    args = _evaluate_args(tmp_path)
    result = CliRunner().invoke(main, [*args, "--out", str(tmp_path / "o")])
    assert result.exit_code == 1
    assert "no runs of level 5, which has telemetry" in result.output


def test_evaluate_passes_its_bayesian_sampler_options_to_the_predictor():
    from click.testing import CliRunner

    from sbi_churn.cli import main
    from sbi_churn.cli.evaluate import make_predictors
    from sbi_churn.predictors.settings import SamplerSettings

    sampler = SamplerSettings(chains=2, warmup=30, draws=20, target_accept=0.9)
    (bayesian,) = make_predictors(
        ["bayesian"],
        extended_seeds=1,
        extended_players=10,
        extended_evaluations=1,
        seed=7,
        bayesian=sampler,
    ).values()
    params = bayesian.get_params()
    assert (params["num_chains"], params["num_warmup"], params["num_samples"]) == (2, 30, 20)
    assert params["target_accept"] == 0.9 and bayesian.seed == 7
    help_text = CliRunner().invoke(main, ["evaluate", "--help"]).output
    for option in ("--bayesian-chains", "--bayesian-warmup", "--bayesian-draws"):
        assert option in help_text
