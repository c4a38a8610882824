"""Errors as a newcomer meets them: one line, naming what is wrong and what to do.

The four situations of a first afternoon: the wrong file, a table with the wrong columns, a
model used before it is fitted, and a command whose optional extra is not installed. Through
the command line every message is ``Error: ...`` on exactly one line, without a traceback.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
from click.testing import CliRunner

from sbi_churn import read_features, read_human, read_runs
from sbi_churn.cli import main
from sbi_churn.tables.errors import MissingExtraError, NotFittedError, TableError, require

DATA = Path(__file__).resolve().parents[1] / "examples" / "data"


def cli_error(args: list[str]) -> str:
    """Run ``sbi-churn ARGS``; assert it fails with one ``Error:`` line; return that line."""
    result = CliRunner().invoke(main, args)
    assert result.exit_code != 0
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(
        result.exception
    )
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: "), result.output
    return lines[0]


def table_error(read, path) -> str:
    """``read(path)`` raises a :class:`TableError`; its message, checked to be one line."""
    with pytest.raises(TableError) as info:
        read(path)
    message = str(info.value)
    assert "\n" not in message
    return message


def test_a_missing_file_is_named_with_the_file_types_expected(tmp_path):
    line = cli_error(["validate", str(tmp_path / "my_runs.csv")])
    assert "my_runs.csv: no such file" in line and ".csv or .parquet" in line


def test_an_unknown_file_type_says_which_types_are_read(tmp_path):
    path = tmp_path / "runs.xlsx"
    path.write_text("level\n1\n")
    line = cli_error(["validate", str(path)])
    assert "runs.xlsx" in line and "expected a .csv or .parquet file" in line


def test_the_wrong_table_for_a_reader_lists_the_columns_it_needs():
    message = table_error(read_runs, DATA / "human.csv")
    assert "human.csv" in message
    assert "this looks like a human table, not a runs table" in message
    assert "expected a runs table with columns level, agent, run" in message


def test_a_missing_column_is_named_with_the_full_contract(tmp_path):
    runs = pd.read_csv(DATA / "runs.csv").drop(columns="passed")
    runs.to_csv(tmp_path / "runs.csv", index=False)
    line = cli_error(["validate", str(tmp_path / "runs.csv")])
    assert "column 'passed': missing required column 'passed'" in line
    assert "goals_cleared" in line  # the expected columns are all listed


def test_a_bad_value_is_named_by_file_row_level_and_column(tmp_path):
    human = pd.read_csv(DATA / "human.csv")
    human.loc[2, "pass_rate"] = 1.2
    human.to_csv(tmp_path / "human.csv", index=False)
    message = table_error(read_human, tmp_path / "human.csv")
    assert "row 3 (level 3), column 'pass_rate'" in message and "[0, 1]" in message


def test_a_runs_table_given_as_features_says_to_compute_features_first():
    message = table_error(read_features, DATA / "runs.csv")
    assert "runs.csv" in message
    assert "looks like a runs table" in message and "sbi-churn features" in message


@pytest.mark.parametrize(
    "name",
    [
        "baseline.BaselinePredictor",
        "extended.ExtendedPredictor",
        "bayesian.BayesianPopulationPredictor",
    ],
)
def test_predict_before_fit_says_to_call_fit_first(name):
    module, cls = name.split(".")
    if importlib.util.find_spec(f"sbi_churn.predictors.{module}") is None:
        pytest.skip(f"sbi_churn.predictors.{module} is not in this checkout")
    predictor = getattr(importlib.import_module(f"sbi_churn.predictors.{module}"), cls)()
    features = pd.DataFrame({"level": [1, 2], "pass_mean": [0.5, 0.4]})
    with pytest.raises(NotFittedError) as info:
        predictor.predict(features)
    message = str(info.value)
    assert "\n" not in message
    assert (
        f"This {cls} is not fitted yet; call {cls}.fit(features, human) before predict()" in message
    )


def test_a_missing_extra_names_the_pip_command():
    with pytest.raises(MissingExtraError) as info:
        require("sbi_churn_no_such_package", "game", "The blast puzzle game")
    message = str(info.value)
    assert "\n" not in message
    assert "install it with: pip install 'sbi-churn[game]'" in message


# Each command runs in a fresh interpreter where the extras' packages cannot be imported
# (``sys.modules[name] = None``), so modules a test session imported earlier do not hide the
# problem.
_NO_EXTRAS = (
    "import sys\n"
    "for name in ('pymunk', 'gymnasium', 'torch', 'ray'):\n"
    "    sys.modules[name] = None\n"
    "from sbi_churn.cli import main\n"
    "main(sys.argv[1:], prog_name='sbi-churn')\n"
)


# A command that needs torch names the agents extra, which brings the game too: one install.
@pytest.mark.parametrize(
    ("args", "extra"),
    [
        (["ladder", "sheet", "sheet.png"], "game"),
        (["playtest", "--agent", "greedy", "--levels", "1", "--out", "r.csv"], "game"),
        (["playtest", "--agent", "ppo", "--levels", "1", "--out", "r.csv"], "agents"),
        (["playtest", "--agent", "mcts-drl-myopic", "--levels", "1", "--out", "r.csv"], "agents"),
        (["train-ppo", "--out", "ckpt"], "agents"),
        (["table2", "--checkpoint", ".", "--out", "t2"], "agents"),
        (["benchmark", "curves", "--out", "bench", "--levels", "1"], "game"),
    ],
    ids=[
        "ladder",
        "playtest-greedy",
        "playtest-ppo",
        "playtest-mcts-drl",
        "train-ppo",
        "table2",
        "benchmark-curves",
    ],
)
def test_a_command_without_its_extra_says_which_extra_to_install(args, extra, tmp_path):
    result = subprocess.run(
        [sys.executable, "-c", _NO_EXTRAS, *args],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 1
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: "), result.stderr[-2000:]
    assert f"pip install 'sbi-churn[{extra}]'" in lines[0]


@pytest.mark.parametrize(
    ("code", "extra"),
    [
        ("import sbi_churn.env", "game"),
        ("from sbi_churn.env.physics import FIDELITIES", "game"),
        ("from sbi_churn.agents.players import _policy; _policy('ckpt')", "agents"),
        ("import sbi_churn.agents.ppo", "agents"),
        ("from sbi_churn.agents.networks import ActorCritic", "agents"),
    ],
    ids=["env", "env-submodule", "ppo-policy", "ppo-module", "ppo-networks"],
)
def test_python_code_without_an_extra_ends_in_one_line_naming_it(code, extra, tmp_path):
    # What a script or notebook shows: the traceback's last line is the whole story.
    if extra == "agents" and importlib.util.find_spec("pymunk") is None:
        pytest.skip("the agents without torch are reached only where the game is installed")
    hide = "pymunk', 'gymnasium', 'torch" if extra == "game" else "torch"
    program = f"import sys\nfor name in ('{hide}',):\n    sys.modules[name] = None\n{code}\n"
    result = subprocess.run(
        [sys.executable, "-c", program], cwd=tmp_path, capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 1
    last = result.stderr.strip().splitlines()[-1]
    assert last.startswith("sbi_churn.tables.errors.MissingExtraError: "), result.stderr[-2000:]
    assert f"pip install 'sbi-churn[{extra}]'" in last


def test_a_csv_separated_by_semicolons_says_so_and_how_to_save_it(tmp_path):
    human = pd.read_csv(DATA / "human.csv")
    human.to_csv(tmp_path / "human.csv", sep=";", index=False)
    line = cli_error(["validate", str(tmp_path / "human.csv")])
    assert "human.csv: the header 'level;pass_rate;churn_rate" in line
    assert "separated by semicolons, not commas" in line and "comma delimited" in line


def test_features_for_an_agent_not_in_the_runs_names_the_file_and_the_agents_it_has(tmp_path):
    line = cli_error(
        ["features", str(DATA / "runs.csv"), "--agent", "mcts", "--set", "F3", "--out", "f"]
    )
    assert "runs.csv, column 'agent': no runs of agent 'mcts'" in line
    assert "one of the agents in the table (ppo)" in line


def test_predict_from_a_missing_folder_says_so_and_where_fits_come_from(tmp_path):
    features = tmp_path / "features.csv"
    pd.DataFrame({"level": [1, 2], "pass_mean": [0.5, 0.4]}).to_csv(features, index=False)
    args = ["predict", "--posterior", str(tmp_path / "my_fit"), "--features", str(features)]
    line = cli_error([*args, "--out", str(tmp_path / "out")])
    assert "my_fit: no such folder" in line and "output folder of 'sbi-churn fit'" in line


def test_predict_from_a_folder_that_is_not_a_fit_says_where_fits_come_from(tmp_path):
    features = tmp_path / "features.csv"
    pd.DataFrame({"level": [1, 2], "pass_mean": [0.5, 0.4]}).to_csv(features, index=False)
    line = cli_error(
        [
            "predict",
            "--posterior",
            str(tmp_path),
            "--features",
            str(features),
            "--out",
            str(tmp_path / "out"),
        ]
    )
    assert "not a stored model (model.json, " in line and "sbi-churn fit" in line
