"""`sbi-churn validate`: exit 0 on valid tables; one line naming row and column otherwise."""

from __future__ import annotations

import shutil
import subprocess
import sys
from importlib.resources import files
from pathlib import Path

import pandas as pd
import pytest
from click.testing import CliRunner

from sbi_churn.cli import main

EXAMPLE = files("sbi_churn") / "data" / "example"


def _runs() -> pd.DataFrame:
    return pd.read_csv(EXAMPLE / "runs.csv")


def _human() -> pd.DataFrame:
    return pd.read_csv(EXAMPLE / "human.csv")


def _set(table: pd.DataFrame, row: int, column: str, value) -> pd.DataFrame:
    table = table.astype({column: object})
    table.loc[row, column] = value
    return table


# name -> (table, file suffix, expected row or None, expected column)
CORRUPT = {
    "missing_column": (lambda: _runs().drop(columns="goals_cleared"), "csv", None, "goals_cleared"),
    "extra_human_column": (lambda: _human().assign(note="x"), "csv", None, "note"),
    "text_in_int": (lambda: _set(_runs(), 4, "moves_used", "many"), "csv", 5, "moves_used"),
    "fraction_in_int": (lambda: _set(_runs(), 2, "run", 1.5), "csv", 3, "run"),
    "bad_bool": (lambda: _set(_runs(), 7, "passed", "perhaps"), "csv", 8, "passed"),
    "duplicate_key": (
        lambda: pd.concat([_runs(), _runs().iloc[[3]]]),
        "csv",
        97,
        "level, agent, run",
    ),
    "nan": (lambda: _set(_human(), 1, "churn_rate", None), "csv", 2, "churn_rate"),
    "rate_above_one": (lambda: _set(_human(), 2, "pass_rate", 1.2), "csv", 3, "pass_rate"),
    "rate_below_zero": (lambda: _set(_human(), 0, "churn_rate", -0.1), "parquet", 1, "churn_rate"),
    "moves_over_budget": (
        lambda: _runs().assign(moves_used=lambda d: d["moves_used"].where(d.index != 9, 999)),
        "parquet",
        10,
        "moves_used",
    ),
    "goals_over_required": (
        lambda: _runs().assign(
            goals_cleared=lambda d: d["goals_cleared"].where(d.index != 0, d["goals_required"] + 1)
        ),
        "csv",
        1,
        "goals_cleared",
    ),
    "level_zero": (lambda: _set(_human(), 5, "level", 0), "csv", 6, "level"),
    "empty": (lambda: _human().iloc[:0], "csv", None, None),
}


@pytest.mark.parametrize("name", sorted(CORRUPT))
def test_corrupt_table_gives_one_line_and_nonzero_exit(tmp_path: Path, name: str):
    make, suffix, row, column = CORRUPT[name]
    path = tmp_path / f"{name}.{suffix}"
    table = make()
    if suffix == "csv":
        table.to_csv(path, index=False)
    else:
        table.to_parquet(path, index=False)
    result = CliRunner().invoke(main, ["validate", str(path)])
    assert result.exit_code != 0
    lines = result.output.strip().splitlines()
    assert len(lines) == 1, result.output
    assert "Traceback" not in result.output
    assert str(path) in lines[0]
    if row is not None:
        assert f"row {row}" in lines[0]
    if column is not None:
        assert f"column '{column}'" in lines[0] or f"'{column}'" in lines[0]


def test_valid_examples_exit_zero():
    for name in ("runs.csv", "human.csv"):
        result = CliRunner().invoke(main, ["validate", str(EXAMPLE / name)])
        assert result.exit_code == 0, result.output
        assert "valid" in result.output


def test_installed_entry_point_reports_version_and_errors_without_traceback(tmp_path: Path):
    exe = shutil.which("sbi-churn", path=str(Path(sys.executable).parent))
    assert exe, "the sbi-churn entry point is not installed beside this interpreter"
    version = subprocess.run([exe, "--version"], capture_output=True, text=True, check=True)
    assert version.stdout.startswith("sbi-churn, version ")
    bad = tmp_path / "human.csv"
    _set(_human(), 2, "pass_rate", 7).to_csv(bad, index=False)
    result = subprocess.run([exe, "validate", str(bad)], capture_output=True, text=True)
    assert result.returncode == 1
    assert "Traceback" not in result.stderr
    assert "row 3 (level 3), column 'pass_rate'" in result.stderr
