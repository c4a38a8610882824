"""Features from hand-made Runs tables: exact values, best-run selection, MCTS + DRL, bad input."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sbi_churn import TableError
from sbi_churn.features import (
    FEATURE_SETS,
    best_run_column,
    compute_feature_tables,
    compute_features,
)
from sbi_churn.features.correlation import best_run_correlation
from sbi_churn.worlds.synthetic import simulate_study


def make_runs(spec: dict[int, list[tuple]], agent: str = "ppo") -> pd.DataFrame:
    """Rows ``(passed, moves_used, move_budget, goals_cleared, goals_required)`` per level."""
    rows = []
    for level, runs in spec.items():
        for run, (passed, used, budget, cleared, required) in enumerate(runs):
            rows.append(
                dict(
                    level=level,
                    agent=agent,
                    run=run,
                    seed=100 + run,
                    passed=passed,
                    moves_used=used,
                    move_budget=budget,
                    goals_cleared=cleared,
                    goals_required=required,
                )
            )
    return pd.DataFrame(rows)


# Level 1: moves_left_ratio = [0.5, 0, 0.8, 0], goals_cleared_pct = [1, 0.5, 1, 0.75].
# Level 2: moves_left_ratio = [0.1, 0], goals_cleared_pct = [1, 0].
HAND = {
    1: [(True, 5, 10, 8, 8), (False, 10, 10, 4, 8), (True, 2, 10, 8, 8), (False, 10, 10, 6, 8)],
    2: [(True, 9, 10, 5, 5), (False, 10, 10, 0, 5)],
}


def test_f3_is_the_three_all_run_means():
    table = compute_features(make_runs(HAND), "ppo", "F3").set_index("level")
    assert list(table.columns) == ["pass_mean", "goals_cleared_pct_mean", "moves_left_ratio_mean"]
    np.testing.assert_allclose(table.loc[1], [0.5, 3.25 / 4, 1.3 / 4])
    np.testing.assert_allclose(table.loc[2], [0.5, 0.5, 0.05])


def test_f16_has_sixteen_columns_with_population_std_and_linear_percentiles():
    table = compute_features(make_runs(HAND), "ppo", "F16").set_index("level")
    assert table.shape[1] == 16
    row = table.loc[1]
    assert row["pass_std"] == pytest.approx(0.5)  # population sd of [1, 0, 1, 0]
    goals = np.array([1, 0.5, 1, 0.75])
    assert row["goals_cleared_pct_std"] == pytest.approx(goals.std())
    # Linear interpolation on sorted [0.5, 0.75, 1, 1]: position q * 3.
    assert row["goals_cleared_pct_p05"] == pytest.approx(0.5 + 0.15 * 0.25)
    assert row["goals_cleared_pct_p50"] == pytest.approx(0.875)
    assert row["moves_left_ratio_p75"] == pytest.approx(0.5 + 0.25 * 0.3)
    assert table.loc[2, "moves_left_ratio_p10"] == pytest.approx(0.01)


def test_f20_adds_min_and_max_to_f16():
    f16 = compute_features(make_runs(HAND), "ppo", "F16").set_index("level")
    f20 = compute_features(make_runs(HAND), "ppo", "F20").set_index("level")
    assert set(f20.columns) - set(f16.columns) == {
        "goals_cleared_pct_min",
        "goals_cleared_pct_max",
        "moves_left_ratio_min",
        "moves_left_ratio_max",
    }
    assert f20.loc[1, "moves_left_ratio_max"] == pytest.approx(0.8)
    assert f20.loc[1, "goals_cleared_pct_min"] == pytest.approx(0.5)
    pd.testing.assert_frame_equal(f20[f16.columns], f16)


def test_best_runs_rank_passed_then_moves_left_then_goals_cleared():
    # 20 runs: ceil(0.15 * 20) = 3 best by moves left, ceil(0.05 * 20) = 1 best overall.
    runs = [(False, 10, 10, 9, 10)] * 10  # failures with 90 % goals: rank below every pass
    runs += [(True, 10 - k, 10, 10, 10) for k in range(10)]  # moves left 0..9
    table = compute_features(make_runs({1: runs}), "ppo", "F3P").set_index("level")
    assert table.loc[1, "pass_mean"] == pytest.approx(0.5)
    assert table.loc[1, "moves_left_ratio_best15_mean"] == pytest.approx((0.9 + 0.8 + 0.7) / 3)
    assert table.loc[1, "goals_cleared_pct_best5_mean"] == pytest.approx(1.0)

    # No pass at all: the best runs are the ones with most goals cleared.
    fails = [(False, 10, 10, c, 10) for c in (2, 9, 4, 7, 1, 3, 8, 5, 6, 0)] * 2
    table = compute_features(make_runs({1: fails}), "ppo", "F3P").set_index("level")
    assert table.loc[1, "goals_cleared_pct_best5_mean"] == pytest.approx(0.9)
    assert table.loc[1, "moves_left_ratio_best15_mean"] == 0.0


def test_best_run_fractions_are_parameters_and_named_in_the_columns():
    runs = make_runs({1: [(True, 10 - k, 10, 10, 10) for k in range(8)]})
    table = compute_features(
        runs, "ppo", "F3P", moves_left_best_fraction=0.25, goals_best_fraction=0.125
    )
    assert best_run_column("moves_left_ratio", 0.25) in table.columns
    assert best_run_column("goals_cleared_pct", 0.125) == "goals_cleared_pct_best12p5_mean"
    assert table["moves_left_ratio_best25_mean"].iloc[0] == pytest.approx((0.7 + 0.6) / 2)


def test_mcts_f3p_combines_mcts_f3_with_drl_best_runs():
    drl = make_runs({1: [(True, 19 - k, 20, 10, 10) for k in range(20)]}, agent="ppo")
    mcts = make_runs({1: [(True, 4, 10, 5, 5), (False, 10, 10, 2, 5)]}, agent="mcts-drl-myopic")
    runs = pd.concat([drl, mcts], ignore_index=True)
    table = compute_features(runs, "mcts-drl-myopic", "F3P").set_index("level")
    assert list(table.columns) == [
        "pass_mean",
        "goals_cleared_pct_mean",
        "moves_left_ratio_mean",
        "moves_left_ratio_best15_mean",
        "goals_cleared_pct_best5_mean",
    ]
    # F3 from the two MCTS runs.
    np.testing.assert_allclose(table.loc[1].iloc[:3], [0.5, 0.7, 0.3])
    # Best 3 of the 20 DRL runs by moves left: ratios 1.0, 0.95, 0.9 (moves used 0, 1, 2).
    assert table.loc[1, "moves_left_ratio_best15_mean"] == pytest.approx(0.95)
    # Without the combination, the MCTS agent's own best runs.
    own = compute_features(runs, "mcts-drl-myopic", "F3P", best_run_agent=None)
    assert own["moves_left_ratio_best15_mean"].iloc[0] == pytest.approx(0.6)


def test_every_feature_set_gives_a_valid_table_for_every_agent():
    study = simulate_study(12, n_players=2000, seed=3)
    tables = compute_feature_tables(study.runs, feature_sets=FEATURE_SETS)
    assert len(tables) == 2 * len(FEATURE_SETS)
    for table in tables.values():
        assert table["level"].tolist() == list(range(1, 13))
        assert np.isfinite(table.drop(columns="level").to_numpy()).all()


def test_runs_lacking_a_level_with_telemetry_is_a_clear_error():
    runs = make_runs({1: HAND[1], 3: HAND[2]})
    human = pd.DataFrame({"level": [1, 2, 3], "pass_rate": 0.5, "churn_rate": 0.01})
    with pytest.raises(TableError, match="no runs of level 2, which has telemetry"):
        compute_features(runs, "ppo", "F3", human=human)


def test_human_levels_beyond_the_runs_is_a_clear_error():
    human = pd.DataFrame({"level": [1, 2, 5], "pass_rate": 0.5, "churn_rate": 0.01})
    with pytest.raises(TableError, match="level 5 has telemetry but agent 'ppo' has no runs"):
        compute_features(make_runs(HAND), "ppo", "F3", human=human)


def test_unknown_agent_and_feature_set_are_clear_errors():
    with pytest.raises(TableError, match="no runs of agent 'mcts'"):
        compute_features(make_runs(HAND), "mcts", "F3")
    with pytest.raises(TableError, match="unknown feature set 'F4'"):
        compute_features(make_runs(HAND), "ppo", "F4")


def test_mcts_f3p_without_drl_runs_is_a_clear_error():
    runs = make_runs(HAND, agent="mcts-drl-myopic")
    with pytest.raises(TableError, match="no runs of agent 'ppo'"):
        compute_features(runs, "mcts-drl-myopic", "F3P")


def test_best_run_correlation_table_has_one_row_per_percentage_and_feature():
    study = simulate_study(40, n_players=3000, seed=1, agents=None)
    table = best_run_correlation(study.runs, study.human, "ppo", percentages=(5, 15, 100))
    assert len(table) == 9
    all_runs = table[table["best_run_pct"] == 100].set_index("feature")["spearman_rho"]
    f3 = compute_features(study.runs, "ppo", "F3").merge(study.human, on="level")
    expected = f3[["pass_mean", "pass_rate"]].corr(method="spearman").iloc[0, 1]
    assert all_runs["pass_mean"] == pytest.approx(expected)
    assert (table["n_levels"] == 40).all()
