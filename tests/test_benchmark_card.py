"""The benchmark's data card is written from the files, and the CLI steps chain."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from sbi_churn.cli import main
from sbi_churn.cli.benchmark import _read_curves, _write_curves
from sbi_churn.virtual_humans.cohort import SkillCurves


def test_cohort_and_card_from_committed_style_curves(tmp_path):
    grid = np.linspace(-3, 3, 5)
    difficulty = np.linspace(-1, 1, 8)
    p = 0.02 + 0.96 / (1 + np.exp(-(grid[None] - difficulty[:, None])))
    curves = SkillCurves(grid, p, 0.4 * p)
    _write_curves(curves, tmp_path / "skill_curves.csv")
    back = _read_curves(tmp_path / "skill_curves.csv")
    np.testing.assert_array_equal(back.pass_probability, curves.pass_probability)
    (tmp_path / "skill_curves_settings.json").write_text(json.dumps({"episodes": 3}))

    runner = CliRunner()
    args = ["benchmark", "cohort", "--out", str(tmp_path), "--players", "800"]
    result = runner.invoke(main, args)
    assert result.exit_code == 0, result.output
    human = pd.read_csv(tmp_path / "human.csv")
    assert len(human) == 8 and human["players"].iat[0] == 800

    result = runner.invoke(main, ["benchmark", "card", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    card = (tmp_path / "README.md").read_text()
    assert "virtual-human benchmark, not human data" in card
    assert f"{human['pass_rate'].min():.3f}" in card
    assert (tmp_path / "figure1_pass_vs_churn.png").stat().st_size > 10_000


def test_cohort_without_curves_is_a_clear_error(tmp_path):
    result = CliRunner().invoke(main, ["benchmark", "cohort", "--out", str(tmp_path)])
    assert result.exit_code == 1
    assert "run `sbi-churn benchmark curves` first" in result.output


def test_curves_refuse_to_resume_with_other_settings(tmp_path):
    from sbi_churn.cli.benchmark import _check_resume_settings
    from sbi_churn.tables.errors import SbiChurnError

    path = tmp_path / "skill_curves_settings.json"
    _check_resume_settings(path, {"episodes": 20, "skills": (0.0, 1.0)})
    _check_resume_settings(path, {"episodes": 20, "skills": (0.0, 1.0)})  # same: resumes
    with pytest.raises(SbiChurnError, match="episodes differ"):
        _check_resume_settings(path, {"episodes": 8, "skills": (0.0, 1.0)})


def test_card_runs_columns_show_the_median_budget_its_multiple_of_the_limit_and_search(
    tmp_path,
):
    from sbi_churn.virtual_humans.card import _runs_section

    runs = pd.DataFrame(
        {
            "level": [1, 1, 2, 2],
            "agent": "ppo",
            "move_budget": [32, 32, 100, 120],
            "budget_multiplier": 4.0,
        }
    )
    runs.to_csv(tmp_path / "runs_ppo.csv", index=False)
    mcts = runs.assign(agent="mcts-drl-myopic", iterations=25, planning_fidelity="planning")
    mcts.to_csv(tmp_path / "runs_mcts.csv", index=False)
    header, _, mcts_row, ppo_row = _runs_section(tmp_path)[2:6]
    assert [c.strip() for c in header.split("|")[-3:-1]] == ["median move budget", "search"]
    assert ppo_row.split("|")[-3].strip() == "66 moves (4 × the human move limit)"
    assert ppo_row.split("|")[-2].strip() == "—"
    assert mcts_row.split("|")[-2].strip() == "25 iterations per move, planning fidelity planning"


def test_card_regenerate_block_keeps_each_continued_command_on_its_own_lines():
    from sbi_churn.virtual_humans.card import REGENERATE

    lines = REGENERATE.splitlines()
    continued = [i for i, line in enumerate(lines) if line.endswith("\\")]
    assert continued, "the playtest commands are continued over two lines"
    # A continuation is indented (options, or more input files), never a new command.
    assert all(
        lines[i + 1].startswith("    ") and not lines[i + 1].lstrip().startswith("sbi-churn")
        for i in continued
    )


def test_card_lists_the_bundled_feature_tables_with_their_columns(tmp_path):
    from sbi_churn.virtual_humans.card import _features_section

    assert _features_section(tmp_path) == []  # no features/ folder: no section
    (tmp_path / "features").mkdir()
    table = pd.DataFrame({"level": [1, 2, 3], "pass_mean": 0.5, "moves_left_ratio": 0.2})
    table.to_csv(tmp_path / "features" / "features_ppo_F3.csv", index=False)
    lines = _features_section(tmp_path)
    assert lines[0] == "## Features"
    assert "| `features/features_ppo_F3.csv` | 3 | `pass_mean`, `moves_left_ratio` |" in lines


def test_bundled_features_are_the_features_of_the_bundled_runs():
    # A rerun of playtest changes the runs; this catches features left behind (the card's
    # regenerate block has the command that rewrites them).
    from importlib.resources import files

    from sbi_churn.features import compute_features
    from sbi_churn.tables.io import read_features, read_runs

    folder = files("sbi_churn") / "data" / "benchmark"
    runs = pd.concat(
        [read_runs(folder / f"runs_{agent}.parquet") for agent in ("ppo", "mcts-drl-myopic")],
        ignore_index=True,
    )
    bundled = sorted((folder / "features").glob("features_*.csv"))
    assert len(bundled) == 6
    for path in bundled:
        agent, feature_set = path.stem.removeprefix("features_").rsplit("_", 1)
        expected = compute_features(runs, agent, feature_set)
        stored = read_features(path)
        pd.testing.assert_frame_equal(
            stored.reset_index(drop=True), expected.reset_index(drop=True), rtol=1e-12
        )
