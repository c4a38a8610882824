"""Table 2: hardest levels, per-method summaries and the Markdown layout."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest
from sbi_churn.agents.players import AgentSpec
from sbi_churn.agents.runner import playtest
from sbi_churn.agents.table2 import run_table2
from toy_game import TOY

from sbi_churn.studies.reproduction import HARDEST_FILE
from sbi_churn.studies.table2 import hardest_levels, summarise, to_markdown
from sbi_churn.tables.io import read_runs


def test_hardest_levels_are_the_lowest_pass_rates():
    rates = pd.DataFrame(
        {"level": [1, 2, 3, 4, 5, 6, 7], "pass_rate": [0.9, 0.1, 0.5, 0.1, 0.2, 0.8, 0.3]}
    )
    assert hardest_levels(rates) == [2, 3, 4, 5, 7]


def test_summary_and_markdown_state_rates_and_how_runs_were_made(tmp_path):
    spec = AgentSpec("mcts-vanilla", game=TOY, mcts={"iterations": 5})
    runs = playtest(spec, [1, 2], 3, tmp_path / "r.csv", progress=False)
    summary = summarise(runs)
    assert list(summary["runs"]) == [3, 3]
    mine = runs[runs["level"] == 1]
    assert summary.loc[0, "pass_rate"] == pytest.approx(mine["passed"].mean())
    text = to_markdown(summary)
    assert "| Vanilla MCTS |" in text and "Pass rate L1" in text
    assert "5 iterations per move, planning fidelity planning" in text


def test_run_table2_writes_the_runs_a_benchmark_folder_holds(tmp_path):
    pytest.importorskip("pymunk")
    summary, _ = run_table2(
        tmp_path,
        checkpoint=None,
        levels=[1],
        mcts_runs=1,
        iterations=2,
        methods=("mcts-vanilla", "mcts-myopic"),
        progress=False,
    )
    runs = read_runs(tmp_path / HARDEST_FILE)
    assert sorted(runs["agent"]) == ["mcts-myopic", "mcts-vanilla"]
    assert list(summary["runs"]) == [1, 1]


def test_ppo_row_can_play_at_the_human_move_limit(tmp_path):
    pytest.importorskip("pymunk")
    pytest.importorskip("torch")
    from sbi_churn import agents

    checkpoint = Path(agents.__file__).parent / "checkpoints" / "ppo_ladder"
    summary, text = run_table2(
        tmp_path,
        checkpoint=str(checkpoint),
        levels=[1],
        ppo_runs=2,
        methods=("ppo",),
        ppo_move_multiplier=1.0,
        progress=False,
    )
    assert list(summary["budget_multiplier"]) == [1.0]
    assert "DRL (PPO): 2 runs per level, game fidelity full, move budget 1 x the human" in text


def test_a_method_without_its_checkpoint_is_refused_before_any_row_is_played(tmp_path):
    from sbi_churn.agents.players import AgentError

    with pytest.raises(AgentError, match="'mcts-drl' needs a PPO checkpoint"):
        run_table2(tmp_path, None, levels=[1], methods=("mcts-vanilla", "mcts-drl"))
    assert not list(tmp_path.iterdir())  # the Vanilla row was not played first
