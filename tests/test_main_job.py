"""The README's main job on the bundled benchmark, at small sampler settings.

The README's first command runs ``sbi-churn forecast`` on the bundled data with the options
named in its code block; this runs the same command with a tiny sampler, so the bundled tables,
the features the command asks for and the report stay consistent.
"""

from __future__ import annotations

import shlex
import subprocess
from pathlib import Path

import pandas as pd
import pytest
from click.testing import CliRunner

from sbi_churn.cli import main

ROOT = Path(__file__).resolve().parents[1]


def readme_forecast_args() -> list[str]:
    """The arguments of ``sbi-churn forecast`` in the README's main command."""
    command = subprocess.run(
        ["bash", str(ROOT / ".ci" / "readme-command"), "main"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    words = shlex.split(command.split("sbi-churn forecast", 1)[1].split("&&", 1)[0])
    return words


@pytest.mark.skipif(
    "sbi-churn forecast" not in (ROOT / "README.md").read_text(),
    reason="the README's main command does not run the forecast yet",
)
def test_the_readme_main_job_runs_on_the_bundled_benchmark(tmp_path):
    small = ["--chains", "1", "--warmup", "30", "--draws", "30", "--compare", "baseline"]
    args = ["forecast", *readme_forecast_args(), *small, "--out", str(tmp_path)]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    predictions = pd.read_csv(tmp_path / "predictions.csv", index_col="level")
    held = predictions[predictions["role"] == "held back"]
    assert held.index.tolist() == list(range(135, 169))
    assert (
        held[["pass_rate_lo", "pass_rate_hi", "churn_rate_lo", "churn_rate_hi"]].notna().all().all()
    )
    assert "| bayesian |" in result.output and "| baseline |" in result.output
    assert (tmp_path / "report.md").is_file() and (tmp_path / "forecast.png").is_file()


def test_the_readme_and_getting_started_quote_the_recorded_main_job():
    """The main job's figures quoted in the README and the getting-started page are those of
    its recorded run, ``benchmarks/results/main_job.txt`` (wall time, fit time, scores)."""
    import re

    record = (ROOT / "benchmarks" / "results" / "main_job.txt").read_text()
    row = next(line for line in record.splitlines() if line.strip().startswith("| bayesian |"))
    _, pass_mse, churn_mse, pass_cover, churn_cover, fit_s = (
        cell.strip() for cell in row.strip().strip("|").split("|")
    )
    wall_s = re.search(r"report\.html \(.*\) in (\d+) s\.", record).group(1)
    readme = (ROOT / "README.md").read_text()
    guide = (ROOT / "docs" / "getting-started.md").read_text()
    for text in (readme, guide):
        assert f"took {wall_s} s" in text
        assert f"{fit_s} s for the Bayesian fit" in text
    churn = f"{float(churn_mse):.2e}".replace("e-0", "e-")
    assert pass_mse in guide and churn in guide
    assert f"{pass_cover.rstrip('%')} % of the pass rates" in guide
    assert f"{churn_cover.rstrip('%')} % of the churn rates" in guide
