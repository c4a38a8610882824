"""Every example script runs on small settings and prints what its docstring promises.

Each script runs in a subprocess, as a user would run it, with ``--quick`` (1 chain x (25
warm-up + 25 draws), trees of at most 15 leapfrog steps, a 4 x 8 type grid: see
``examples/_settings.py``). Sampling then takes seconds; compiling the model is most of what
is left, and the ``quick_jax_env`` fixture (``conftest.py``) shares compiled code between the
scripts and between sessions: ``fit_posterior.py`` and ``diagnostics_and_plots.py`` fit the
same data, so the second reuses the first's sampler, and a second session compiles nothing.
``SBI_CHURN_EXAMPLE_TIMEOUT`` (seconds, default 600) bounds each script.

``playtest_mcts.py`` (extra ``agents``) plays one run of level 1 with the committed PPO
checkpoint at 2 MCTS iterations a move; ``play_level.py`` and ``save_episode_gif.py`` (extra
``play``) are tested in ``test_env_tools.py``.
"""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SMALL = ["--quick"]
TIMEOUT = float(os.environ.get("SBI_CHURN_EXAMPLE_TIMEOUT", "600"))

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("numpyro") is None
    or importlib.util.find_spec("sbi_churn.predictors.bayesian") is None,
    reason="the Bayesian examples need numpyro and the Bayesian predictor",
)


def run_example(name: str, args: list[str], cwd: Path, env: dict[str, str]) -> str:
    """Run ``examples/NAME`` with ``args`` in ``cwd``; return its stdout (fail on error)."""
    result = subprocess.run(
        [sys.executable, str(EXAMPLES / name), *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    return result.stdout


def test_fit_posterior_prints_an_arviz_summary_of_every_global_parameter(tmp_path, quick_jax_env):
    from sbi_churn.population.bayes_model import GLOBAL_SITES

    out = run_example(
        "fit_posterior.py", ["--levels", "12", "--runs", "20", *SMALL], tmp_path, quick_jax_env
    )
    assert "Posterior of the population model, 12 levels" in out
    header = next(line for line in out.splitlines() if line.split()[:2] == ["mean", "sd"])
    assert header.split() == ["mean", "sd", "lo", "hi", "ess_bulk", "ess_tail", "r_hat"]
    rows = {line.split()[0]: line.split()[1:] for line in out.splitlines()[2:] if line.strip()}
    for site in GLOBAL_SITES:
        entries = [k for k in rows if k == site or k.startswith(f"{site}[")]
        assert entries, f"{site} missing from the summary"
        for key in entries:
            mean, sd, lo, hi = map(float, rows[key][:4])
            # A 90 % interval holds about 90 % of the draws, so the mean lies within about
            # 1/sqrt(0.9) sd of it (else those draws alone would give a larger variance; 1.1
            # leaves room for interval ends between draws). With 25 draws of one chain the
            # mean itself can fall outside the interval, pulled by an outlying draw.
            assert lo <= hi and sd >= 0
            assert lo - 1.1 * sd <= mean <= hi + 1.1 * sd, key


def test_predict_new_levels_gives_wider_intervals_to_new_levels(tmp_path, quick_jax_env):
    args = ["--released", "9", "--new", "3", *SMALL]
    out = run_example("predict_new_levels.py", args, tmp_path, quick_jax_env)
    assert "New levels 10..12, 90% intervals:" in out
    table = [line.split() for line in out.splitlines() if re.match(r"^\s*1[012]\s", line)]
    assert [int(row[0]) for row in table] == [10, 11, 12]
    for row in table:
        churn, lo, hi, pass_rate, truth = map(float, row[1:6])
        assert 0 <= lo <= churn <= hi <= 1 and 0 <= pass_rate <= 1 and 0 <= truth <= 1
    widths = re.search(r"released levels (\d+\.\d+), new levels (\d+\.\d+)", out)
    # A new level adds the difficulty residual's prior (difficulty_sd * eps) to everything a
    # released level's interval has, so its interval is wider.
    assert float(widths.group(2)) > float(widths.group(1))


def test_diagnostics_and_plots_warns_on_a_short_single_chain_fit_and_writes_plots(
    tmp_path, quick_jax_env
):
    out = run_example(
        "diagnostics_and_plots.py",
        ["--levels", "12", "--runs", "20", "--out", "diag", *SMALL],
        tmp_path,
        quick_jax_env,
    )
    assert "check(s) failed:" in out
    assert "Only one chain was run" in out and "--chains 4" in out
    for name in ("diagnostics.md", "trace_rank.png", "ppc_levels.png", "retention.png"):
        path = tmp_path / "diag" / name
        assert path.is_file() and path.stat().st_size > 0, name
    assert (tmp_path / "diag" / "diagnostics.md").read_text().startswith("# Posterior diagnostics")


def test_own_data_predicts_every_level_of_the_tiny_csvs_with_intervals(tmp_path, quick_jax_env):
    out = run_example("own_data.py", ["--out", "predictions.csv", *SMALL], tmp_path, quick_jax_env)
    assert "Wrote predictions.csv (12 levels, 3 new)." in out
    table = pd.read_csv(tmp_path / "predictions.csv")
    assert table["level"].tolist() == list(range(1, 13))
    assert table["telemetry"].tolist() == [True] * 9 + [False] * 3
    for rate in ("pass_rate", "churn_rate"):
        assert np.all(table[f"{rate}_lo"] <= table[rate])
        assert np.all(table[rate] <= table[f"{rate}_hi"])


def test_example_data_are_valid_tables_with_new_levels_beyond_the_telemetry():
    from sbi_churn import read_human, read_runs

    runs = read_runs(EXAMPLES / "data" / "runs.csv")
    human = read_human(EXAMPLES / "data" / "human.csv", n_levels=12)
    assert sorted(runs["level"].unique()) == list(range(1, 13))
    assert human["level"].tolist() == list(range(1, 10))
    assert ((human["pass_rate"] > 0) & (human["pass_rate"] < 1)).all()


@pytest.mark.skipif(
    importlib.util.find_spec("torch") is None or importlib.util.find_spec("pymunk") is None,
    reason="MCTS with PPO rollouts needs the agents extra (torch, the game)",
)
def test_playtest_mcts_writes_the_runs_and_prints_the_table2_summary(tmp_path, quick_jax_env):
    checkpoint = EXAMPLES.parent / "agents" / "checkpoints" / "ppo_ladder"
    args = ["--checkpoint", str(checkpoint), "--levels", "1", "--runs", "1", "--iterations", "2"]
    out = run_example("playtest_mcts.py", [*args, "--out", "runs.csv"], tmp_path, quick_jax_env)
    runs = pd.read_csv(tmp_path / "runs.csv")
    assert runs[["level", "agent", "run"]].values.tolist() == [[1, "mcts-drl-myopic", 0]]
    summary = out.splitlines()[0].split()
    assert summary[:3] == ["agent", "level", "pass_rate"] and "iterations" in summary
    assert re.search(r"\d+\.\d\d s per decision on average; table in runs.csv$", out.strip())
