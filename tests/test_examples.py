"""Every example script runs on small settings and prints what its docstring promises.

Each script runs in a subprocess, as a user would run it, with the sampler and type grid made
small (1 chain x (50 warm-up + 50 draws), a 6 x 10 grid). The examples share one persistent
JAX compilation cache for the session, so the compiled sampler of one fit is reused by an
example that fits the same model on the same data. On a loaded 2-core machine one fit still
takes minutes; ``SBI_CHURN_EXAMPLE_TIMEOUT`` (seconds, default 1800) bounds each script.

Examples needing the game or torch (``play_level.py``, ``save_episode_gif.py``,
``playtest_mcts.py``) are tested by their owners' test files.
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
SMALL = ["--chains", "1", "--warmup", "50", "--draws", "50"]
SMALL += ["--grid-skill", "6", "--grid-failures", "10"]
TIMEOUT = float(os.environ.get("SBI_CHURN_EXAMPLE_TIMEOUT", "1800"))

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("numpyro") is None
    or importlib.util.find_spec("sbi_churn.predictors.bayesian") is None,
    reason="the Bayesian examples need numpyro and the Bayesian predictor",
)


@pytest.fixture(scope="module")
def jax_cache(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("jax_cache")


def run_example(name: str, args: list[str], cwd: Path, cache: Path) -> str:
    """Run ``examples/NAME`` with ``args`` in ``cwd``; return its stdout (fail on error)."""
    env = {
        **os.environ,
        "MPLBACKEND": "Agg",
        "JAX_COMPILATION_CACHE_DIR": str(cache),
        "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
    }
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


def test_fit_posterior_prints_an_arviz_summary_of_every_global_parameter(tmp_path, jax_cache):
    from sbi_churn.population.bayes_model import GLOBAL_SITES

    out = run_example(
        "fit_posterior.py", ["--levels", "12", "--runs", "20", *SMALL], tmp_path, jax_cache
    )
    assert "Posterior of the population model, 12 levels" in out
    header = next(line for line in out.splitlines() if line.split()[:2] == ["mean", "sd"])
    assert header.split() == ["mean", "sd", "lo", "hi", "ess_bulk", "ess_tail", "r_hat"]
    rows = {line.split()[0]: line.split()[1:] for line in out.splitlines()[2:] if line.strip()}
    for site in GLOBAL_SITES:
        entries = [k for k in rows if k == site or k.startswith(f"{site}[")]
        assert entries, f"{site} missing from the summary"
        for key in entries:
            mean, _sd, lo, hi = map(float, rows[key][:4])
            assert lo <= mean <= hi


def test_predict_new_levels_gives_wider_intervals_to_new_levels(tmp_path, jax_cache):
    args = ["--released", "12", "--new", "3", *SMALL]
    out = run_example("predict_new_levels.py", args, tmp_path, jax_cache)
    assert "New levels 13..15, 90% intervals:" in out
    table = [line.split() for line in out.splitlines() if re.match(r"^\s*1[345]\s", line)]
    assert [int(row[0]) for row in table] == [13, 14, 15]
    for row in table:
        churn, lo, hi, pass_rate, truth = map(float, row[1:6])
        assert 0 <= lo <= churn <= hi <= 1 and 0 <= pass_rate <= 1 and 0 <= truth <= 1
    widths = re.search(r"released levels (\d+\.\d+), new levels (\d+\.\d+)", out)
    # A new level adds the difficulty residual's prior (difficulty_sd * eps) to everything a
    # released level's interval has, so its interval is wider.
    assert float(widths.group(2)) > float(widths.group(1))


def test_diagnostics_and_plots_warns_on_a_short_single_chain_fit_and_writes_plots(
    tmp_path, jax_cache
):
    out = run_example(
        "diagnostics_and_plots.py",
        ["--levels", "12", "--runs", "20", "--out", "diag", *SMALL],
        tmp_path,
        jax_cache,
    )
    assert "check(s) failed:" in out
    assert "Only one chain was run" in out and "--chains 4" in out
    for name in ("diagnostics.md", "trace_rank.png", "ppc_levels.png", "retention.png"):
        path = tmp_path / "diag" / name
        assert path.is_file() and path.stat().st_size > 0, name
    assert (tmp_path / "diag" / "diagnostics.md").read_text().startswith("# Posterior diagnostics")


def test_own_data_predicts_every_level_of_the_tiny_csvs_with_intervals(tmp_path, jax_cache):
    out = run_example("own_data.py", ["--out", "predictions.csv", *SMALL], tmp_path, jax_cache)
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
