"""The playtesting runner: seeds, resumable output, and identical tables across backends."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pandas as pd
import pytest
from sbi_churn.agents.players import AgentError, AgentSpec, play_run
from sbi_churn.agents.runner import RunStore, parse_levels, playtest, run_seed
from toy_game import TOY

from sbi_churn.tables import validate_runs
from sbi_churn.tables.errors import SbiChurnError
from sbi_churn.tables.io import read_runs

TOY_RANDOM = AgentSpec("random", game=TOY)
TOY_MCTS = AgentSpec("mcts-myopic", game=TOY, mcts={"iterations": 8})


def _comparable(df: pd.DataFrame) -> pd.DataFrame:
    return df.drop(columns=["wall_s"]).sort_values(["level", "agent", "run"]).reset_index(drop=True)


def test_run_seeds_depend_only_on_level_agent_and_run():
    assert run_seed(3, "ppo", 7) == run_seed(3, "ppo", 7)
    seeds = {run_seed(lv, a, r) for lv in (1, 2) for a in ("ppo", "greedy") for r in range(50)}
    assert len(seeds) == 200


def test_parse_levels_reads_ranges_and_lists():
    assert parse_levels("1-3, 7,5") == [1, 2, 3, 5, 7]
    with pytest.raises(SbiChurnError, match="not a level"):
        parse_levels("1-x")


def test_levels_outside_the_ladder_are_refused_before_any_run(tmp_path):
    pytest.importorskip("pymunk")
    out = tmp_path / "runs.parquet"
    with pytest.raises(SbiChurnError, match=r"levels 1-168, not 169, 170 \(2 of 4"):
        playtest(AgentSpec("greedy"), [167, 168, 169, 170], 1, out, progress=False)
    assert not out.exists() and not list(tmp_path.iterdir())
    with pytest.raises(SbiChurnError, match=r"no level_NNN\.json for 2"):
        playtest(AgentSpec("greedy", levels_folder=str(tmp_path)), [2], 1, out, progress=False)


def test_agents_needing_a_policy_ask_for_a_checkpoint():
    with pytest.raises(AgentError, match="checkpoint"):
        AgentSpec("mcts-drl-myopic")


def test_an_mcts_run_states_its_fidelity_and_budget():
    row = play_run(TOY_MCTS, level=2, seed=5)
    assert row["planning_fidelity"] == "planning" and row["iterations"] == 8
    assert row["moves_used"] <= row["move_budget"]
    assert row == {**play_run(TOY_MCTS, level=2, seed=5), "wall_s": row["wall_s"]}


def test_tables_do_not_depend_on_the_number_of_workers(tmp_path):
    one = playtest(
        TOY_RANDOM, [1, 2, 3], 6, tmp_path / "one.csv", workers=1, chunk_size=2, progress=False
    )
    two = playtest(
        TOY_RANDOM, [1, 2, 3], 6, tmp_path / "two.csv", workers=2, chunk_size=4, progress=False
    )
    pd.testing.assert_frame_equal(_comparable(one), _comparable(two))
    validate_runs(read_runs(tmp_path / "one.csv"))


def test_resuming_with_other_settings_is_refused_not_mixed(tmp_path):
    out = tmp_path / "runs.csv"
    playtest(TOY_MCTS, [1], 2, out, chunk_size=1, progress=False)
    playtest(TOY_RANDOM, [1], 2, out, progress=False)  # another agent in the file: fine
    before = read_runs(out)
    more_search = AgentSpec("mcts-myopic", game=TOY, mcts={"iterations": 9})
    with pytest.raises(SbiChurnError, match="mcts-myopic runs were made with iterations 8, not 9"):
        playtest(more_search, [1], 3, out, progress=False)
    bigger_budget = AgentSpec("random", game=TOY, move_budget_multiplier=4)
    with pytest.raises(SbiChurnError, match="made with budget_multiplier 1, not 4"):
        playtest(bigger_budget, [1], 3, out, progress=False)
    pd.testing.assert_frame_equal(read_runs(out), before)
    # The same settings resume as before, the integer column read back with gaps included.
    assert len(playtest(TOY_MCTS, [1], 3, out, chunk_size=1, progress=False)) == 3


KILL_SCRIPT = """
import sys
from sbi_churn.agents.players import AgentSpec
from sbi_churn.agents.runner import playtest
playtest(AgentSpec("random", game="toy_game:TOY_GAME"), range(1, 61), 6, sys.argv[1],
         workers=1, chunk_size=2, progress=False)
"""


def test_runner_resumes_after_a_kill_without_duplicate_or_missing_runs(tmp_path):
    out = tmp_path / "runs.csv"
    store = RunStore(out)
    proc = subprocess.Popen([sys.executable, "-c", KILL_SCRIPT, str(out)])
    try:
        deadline = time.time() + 120
        while time.time() < deadline and len(list(store.parts.glob("*.csv"))) < 3:
            time.sleep(0.05)
            assert proc.poll() is None, "the run finished before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    partial = store.table()
    assert partial is not None and 6 <= len(partial) < 360
    (store.parts / ".half_written.tmp").write_text("level,agent\n3,")  # a write cut short
    table = playtest(TOY_RANDOM, range(1, 61), 6, out, workers=1, chunk_size=2, progress=False)
    keys = set(zip(table["level"], table["run"], strict=True))
    assert len(table) == 360 and keys == {(lv, r) for lv in range(1, 61) for r in range(6)}
    # The resumed runs are the runs an uninterrupted job plays.
    fresh = playtest(TOY_RANDOM, range(1, 4), 6, tmp_path / "fresh.csv", progress=False)
    pd.testing.assert_frame_equal(
        _comparable(fresh), _comparable(table[table["level"] <= 3]), check_dtype=False
    )


def test_ray_and_local_backends_give_identical_tables(tmp_path):
    ray = pytest.importorskip("ray")
    local = playtest(TOY_RANDOM, [1, 4], 5, tmp_path / "local.csv", chunk_size=2, progress=False)
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    try:
        remote = playtest(
            TOY_RANDOM, [1, 4], 5, tmp_path / "ray.csv", backend="ray", chunk_size=3, progress=False
        )
    finally:
        ray.shutdown()
    pd.testing.assert_frame_equal(_comparable(local), _comparable(remote))
