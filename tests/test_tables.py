"""Data contracts: valid tables pass and round-trip; each corruption is one clear error."""

from __future__ import annotations

from importlib.resources import files

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sbi_churn import TableError, read_table, validate_human, validate_runs, write_table
from sbi_churn.tables import add_run_metrics, detect_kind, validate_features

SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def runs_tables(draw) -> pd.DataFrame:
    """Valid Runs tables: a few levels and agents, a few runs each, consistent counts."""
    n_levels = draw(st.integers(1, 5))
    agents = draw(
        st.lists(
            st.sampled_from(["ppo", "mcts-drl-myopic", "random"]),
            min_size=1,
            max_size=3,
            unique=True,
        )
    )
    n_runs = draw(st.integers(1, 4))
    rows = []
    for level in range(1, n_levels + 1):
        for agent in agents:
            for run in range(n_runs):
                budget = draw(st.integers(1, 200))
                required = draw(st.integers(1, 100))
                passed = draw(st.booleans())
                rows.append(
                    {
                        "level": level,
                        "agent": agent,
                        "run": run,
                        "seed": draw(st.integers(0, 2**62)),
                        "passed": passed,
                        "moves_used": draw(st.integers(0, budget)),
                        "move_budget": budget,
                        "goals_required": required,
                        "goals_cleared": required if passed else draw(st.integers(0, required)),
                        "reward": draw(st.floats(-1e6, 1e6, allow_nan=False)),
                    }
                )
    return pd.DataFrame(rows)


@st.composite
def human_tables(draw) -> pd.DataFrame:
    n = draw(st.integers(1, 30))
    levels = draw(st.lists(st.integers(1, 168), min_size=n, max_size=n, unique=True))
    rate = st.floats(0, 1, allow_nan=False)
    table = pd.DataFrame(
        {
            "level": levels,
            "pass_rate": [draw(rate) for _ in levels],
            "churn_rate": [draw(rate) for _ in levels],
        }
    )
    if draw(st.booleans()):
        table["players"] = [draw(st.integers(1, 100_000)) for _ in levels]
    return table


def _assert_names(error: TableError, *, row: int | None, column: str) -> None:
    message = str(error)
    assert "\n" not in message
    assert f"column '{column}'" in message
    if row is not None:
        assert f"row {row}" in message
        assert error.row == row
    assert error.column == column
    assert "expected" in message


@SETTINGS
@given(runs_tables(), st.sampled_from(["csv", "parquet"]))
def test_valid_runs_round_trip_exactly(tmp_path_factory, runs, fmt):
    _assert_round_trip(validate_runs(runs), "runs", tmp_path_factory.mktemp("rt") / f"r.{fmt}")


@SETTINGS
@given(human_tables(), st.sampled_from(["csv", "parquet"]))
def test_valid_human_round_trip_exactly(tmp_path_factory, human, fmt):
    _assert_round_trip(validate_human(human), "human", tmp_path_factory.mktemp("rt") / f"h.{fmt}")


def _assert_round_trip(table: pd.DataFrame, kind: str, path) -> None:
    """Written to ``path`` and read back, ``table`` is recognised as ``kind`` and unchanged."""
    write_table(table, path)
    read_kind, back = read_table(path)
    assert read_kind == kind
    pd.testing.assert_frame_equal(back, table, check_exact=True)


# One corruption of one field of one row; each names the row and the column:
# (column, bad value or a function of the table giving it, dtype the column is cast to first).
RUNS_CORRUPTIONS = {
    "nan": ("moves_used", np.nan, float),
    "text_in_int": ("run", "three", object),
    "fraction_in_int": ("goals_cleared", 0.5, float),
    "not_a_bool": ("passed", "maybe", object),
    "moves_over_budget": ("moves_used", lambda t: t["move_budget"] + 1, None),
    "goals_over_required": ("goals_cleared", lambda t: t["goals_required"] + 1, None),
    "negative_moves": ("moves_used", -1, None),
    "level_zero": ("level", 0, None),
    "empty_agent": ("agent", " ", None),
}


def _corrupt(table: pd.DataFrame, i: int, column: str, value, dtype) -> pd.DataFrame:
    """``table`` with row ``i`` of ``column`` set to ``value`` (after casting to ``dtype``)."""
    if dtype is not None:
        table = table.astype({column: dtype})
    bad = value(table) if callable(value) else value
    return table.assign(**{column: table[column].where(table.index != i, bad)})


@SETTINGS
@given(runs_tables(), st.sampled_from(sorted(RUNS_CORRUPTIONS)), st.data())
def test_each_runs_corruption_is_one_clear_error(runs, name, data):
    i = data.draw(st.integers(0, len(runs) - 1))
    column, value, dtype = RUNS_CORRUPTIONS[name]
    with pytest.raises(TableError) as info:
        validate_runs(_corrupt(runs, i, column, value, dtype), source="runs.csv")
    _assert_names(info.value, row=i + 1, column=column)
    assert info.value.source == "runs.csv"


@SETTINGS
@given(runs_tables(), st.data())
def test_duplicate_run_key_names_the_second_row(runs, data):
    i = data.draw(st.integers(0, len(runs) - 1))
    doubled = pd.concat([runs, runs.iloc[[i]]], ignore_index=True)
    with pytest.raises(TableError, match="duplicate key") as info:
        validate_runs(doubled)
    _assert_names(info.value, row=len(runs) + 1, column="level, agent, run")
    assert f"first seen at row {i + 1}" in str(info.value)


@SETTINGS
@given(runs_tables(), st.sampled_from(["level", "agent", "passed", "moves_used", "goals_cleared"]))
def test_missing_runs_column_is_named(runs, column):
    with pytest.raises(TableError, match=f"missing required column '{column}'") as info:
        validate_runs(runs.drop(columns=column))
    assert info.value.column == column


@SETTINGS
@given(
    human_tables(),
    st.sampled_from(["pass_rate", "churn_rate"]),
    st.data(),
    st.sampled_from([-0.01, 1.5, np.inf]),
)
def test_rate_outside_unit_interval_is_an_error(human, column, data, bad):
    i = data.draw(st.integers(0, len(human) - 1))
    human = human.copy()
    human.loc[i, column] = bad
    with pytest.raises(TableError) as info:
        validate_human(human)
    _assert_names(info.value, row=i + 1, column=column)
    assert info.value.level == human.loc[i, "level"]


def test_unexpected_human_column_is_named():
    human = pd.DataFrame({"level": [1], "pass_rate": [0.5], "churn_rate": [0.01], "pass_rte": [1]})
    with pytest.raises(TableError, match="unexpected column 'pass_rte'"):
        validate_human(human)


def test_empty_table_is_an_error():
    with pytest.raises(TableError, match="empty"):
        validate_human(pd.DataFrame(columns=["level", "pass_rate", "churn_rate"]))


def test_levels_beyond_the_sequence_are_errors():
    human = pd.DataFrame({"level": [1, 200], "pass_rate": [0.5, 0.4], "churn_rate": [0.01, 0.02]})
    with pytest.raises(TableError, match="level 200 does not exist") as info:
        validate_human(human, n_levels=168)
    assert info.value.row == 2


def test_features_need_finite_floats_and_one_feature():
    with pytest.raises(TableError, match="no feature columns"):
        validate_features(pd.DataFrame({"level": [1, 2]}))
    with pytest.raises(TableError, match="not finite") as info:
        validate_features(pd.DataFrame({"level": [1, 2], "pass_mean": [0.3, np.inf]}))
    assert (info.value.row, info.value.column) == (2, "pass_mean")


def test_lossless_conversions_only():
    runs = validate_runs(
        pd.DataFrame(
            {
                "level": [1.0],
                "agent": ["ppo"],
                "run": ["0"],
                "seed": [7],
                "passed": ["true"],
                "moves_used": [3],
                "move_budget": [5],
                "goals_required": [4],
                "goals_cleared": [4],
            }
        )
    )
    assert runs.dtypes["level"] == np.int64 and runs.dtypes["passed"] == np.dtype(bool)
    assert runs.loc[0, "run"] == 0 and runs.loc[0, "passed"]


def test_derived_run_metrics_follow_the_design_brief():
    runs = validate_runs(
        pd.DataFrame(
            {
                "level": [1, 1],
                "agent": ["ppo", "ppo"],
                "run": [0, 1],
                "seed": [1, 2],
                "passed": [True, False],
                "moves_used": [12, 40],
                "move_budget": [40, 40],
                "goals_required": [20, 20],
                "goals_cleared": [20, 5],
            }
        )
    )
    metrics = add_run_metrics(runs)
    assert metrics["moves_left"].tolist() == [28, 0]
    assert metrics["moves_left_ratio"].tolist() == [0.7, 0.0]
    assert metrics["goals_cleared_pct"].tolist() == [1.0, 0.25]


def test_kind_is_detected_from_columns():
    assert detect_kind(["level", "agent", "run", "passed"]) == "runs"
    assert detect_kind(["level", "pass_rate", "churn_rate"]) == "human"
    assert detect_kind(["level", "pass_mean"]) == "features"


def test_unknown_suffix_and_missing_file_are_errors(tmp_path):
    with pytest.raises(TableError, match="unknown file type"):
        read_table(tmp_path / "runs.xlsx")
    with pytest.raises(TableError, match="no such file"):
        read_table(tmp_path / "runs.csv")


def test_a_table_of_another_kind_is_named_as_such():
    runs = pd.read_csv(files("sbi_churn") / "data" / "example" / "runs.csv")
    with pytest.raises(TableError, match=r"looks like a runs table.*sbi-churn features"):
        validate_features(runs)
    human = pd.read_csv(files("sbi_churn") / "data" / "example" / "human.csv")
    with pytest.raises(TableError, match="looks like a human table, not a runs table"):
        validate_runs(human)
