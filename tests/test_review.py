"""Levels to review: the decision table computed from predictive draws, written as files.

A stand-in predictor with draws given up front (``draws_predictor.py``) keeps the arithmetic
checkable by hand; the command-line tests (test_forecast.py, test_cli_fit.py) run it on real
fits.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from draws_predictor import small_world  # tests/ is on sys.path (conftest.py)

from sbi_churn.reports.review import REVIEW_FILE, review_markdown, write_levels_to_review
from sbi_churn.studies.review import (
    NOMINAL_PLAYERS,
    ReviewThresholds,
    levels_to_review,
    new_levels,
    observed_retention,
    review_thresholds,
    starting_players,
)
from sbi_churn.tables.errors import SbiChurnError

N_DRAWS = 4000


@pytest.fixture
def world():
    return small_world(n_draws=N_DRAWS)


THRESHOLDS = ReviewThresholds(churn=0.04, pass_rate=0.5)


def test_the_risky_levels_rank_first_with_their_reason(world):
    predictor, features = world
    table = levels_to_review(predictor, features, [4, 5, 6], thresholds=THRESHOLDS)
    assert set(table.index[:2]) == {4, 5} and table.index[2] == 6
    assert list(table["rank"]) == [1, 2, 3]
    assert table.loc[4, "reasons"] == "pass rate low" and table.loc[5, "reasons"] == "churn high"
    assert table.loc[[4, 5], "flagged"].all() and not table.loc[6, "flagged"]
    # Probabilities are shares of draws beyond the threshold: binomial standard error.
    expected = (predictor.churn_draws[:, 4] > THRESHOLDS.churn).mean()
    se = np.sqrt(0.25 / N_DRAWS)
    assert table.loc[5, "p_churn_high"] == pytest.approx(expected, abs=1e-12)
    assert table.loc[5, "p_churn_high"] > 1 - 4 * se and table.loc[6, "p_churn_high"] < 4 * se


def test_players_lost_are_players_reaching_times_churn_draw_by_draw(world):
    predictor, features = world
    table = levels_to_review(predictor, features, [5], thresholds=THRESHOLDS, players=10_000)
    churn = predictor.churn_draws
    reaching = 10_000 * np.prod(1 - churn[:, :4], axis=1)
    lost = reaching * churn[:, 4]
    row = table.loc[5]
    assert row["players_reaching"] == pytest.approx(reaching.mean())
    assert row["players_lost"] == pytest.approx(lost.mean())
    assert row["players_lost_lo"] == pytest.approx(np.quantile(lost, 0.05))
    assert row["players_lost_hi"] == pytest.approx(np.quantile(lost, 0.95))


def test_the_change_at_the_end_is_against_leaving_the_level_out(world):
    predictor, features = world
    table = levels_to_review(predictor, features, [5], thresholds=THRESHOLDS, players=10_000)
    churn = predictor.churn_draws
    change = 10_000 * (np.prod(1 - churn, axis=1) - np.prod(1 - churn[:, [0, 1, 2, 3, 5]], axis=1))
    row = table.loc[5]
    assert row["last_level_change"] == pytest.approx(change.mean())
    assert row["last_level_change_lo"] <= row["last_level_change"] <= row["last_level_change_hi"]
    assert row["last_level_change_hi"] < 0  # a level that loses 8 % costs players at the end


def test_point_predictors_get_the_same_thresholds_on_their_point_predictions(world):
    predictor, features = world
    point = pd.DataFrame(
        {"pass_rate": [0.9, 0.9, 0.9, 0.6, 0.3, 0.9], "churn_rate": [0.01] * 4 + [0.05, 0.01]},
        index=pd.Index(range(1, 7), name="level"),
    )
    table = levels_to_review(
        predictor, features, [4, 5], thresholds=THRESHOLDS, point_predictions={"baseline": point}
    )
    assert not table.loc[4, "baseline_pass_low"] and table.loc[5, "baseline_pass_low"]
    assert table.loc[5, "baseline_churn_high"] and not table.loc[4, "baseline_churn_high"]
    assert table.attrs["point_predictors"] == ["baseline"]


def test_default_thresholds_are_the_released_levels_quantiles():
    human = pd.DataFrame(
        {
            "level": range(1, 11),
            "pass_rate": np.linspace(0.1, 1, 10),
            "churn_rate": np.r_[1:11] / 100,
        }
    )
    thresholds = review_thresholds(human)
    assert thresholds.churn == pytest.approx(np.quantile(human["churn_rate"], 0.9))
    assert thresholds.pass_rate == pytest.approx(np.quantile(human["pass_rate"], 0.1))
    given = review_thresholds(human, churn=0.2)
    assert given.churn == 0.2 and given.pass_rate == thresholds.pass_rate
    with pytest.raises(SbiChurnError, match="churn threshold must be in"):
        review_thresholds(human, churn=1.5)


def test_players_start_from_the_telemetry_or_a_nominal_thousand():
    human = pd.DataFrame({"level": [1, 2], "pass_rate": [0.5, 0.5], "churn_rate": [0.1, 0.1]})
    assert starting_players(human) == (NOMINAL_PLAYERS, True)
    assert starting_players(human.assign(players=[800, 700])) == (800, False)


def test_observed_retention_stops_at_the_first_level_without_telemetry():
    human = pd.DataFrame(
        {"level": [1, 2, 4], "pass_rate": [0.5] * 3, "churn_rate": [0.1, 0.2, 0.3]}
    )
    curve = observed_retention(human)
    assert list(curve.index) == [1, 2] and curve.loc[2] == pytest.approx(0.9 * 0.8)


def test_new_levels_are_changed_ones_and_those_without_telemetry():
    class Fitted:
        feature_names_in_ = np.array(["x"], dtype=object)
        features_fit_ = np.array([[0.0], [1.0], [2.0], [3.0]])

    features = pd.DataFrame({"level": [1, 2, 3, 4, 5], "x": [0.0, 1.5, 2.0, 3.0, 4.0]})
    human = pd.DataFrame({"level": [1, 2, 3], "pass_rate": [0.5] * 3, "churn_rate": [0.1] * 3})
    # 2 changed, 4 never observed, 5 appended.
    assert new_levels(Fitted(), features, human) == [2, 4, 5]


def test_the_table_is_written_as_csv_and_summarised_in_markdown(world, tmp_path):
    predictor, features = world
    human = pd.DataFrame(
        {
            "level": [1, 2, 3],
            "pass_rate": [0.9, 0.8, 0.7],
            "churn_rate": [0.01, 0.02, 0.03],
            "players": [5000, 4900, 4800],
        }
    )
    table = write_levels_to_review(predictor, features, human, [4, 5, 6], tmp_path)
    written = pd.read_csv(tmp_path / REVIEW_FILE)
    assert list(written["level"]) == list(table.index)
    assert table.attrs["players"] == 5000
    text = "\n".join(review_markdown(table))
    assert "## Levels to review" in text and "2 of 3 new level(s) flagged" in text
    assert "| 1 | **" in text  # the first row is a flagged level, in bold
    assert "counted from the 5,000 who start level 1" in text


def test_a_level_to_review_must_be_in_the_sequence(world):
    predictor, features = world
    with pytest.raises(SbiChurnError, match="level 9 to review is not in the features"):
        levels_to_review(predictor, features, [9], thresholds=THRESHOLDS)
