"""A newcomer goes from the README to predictions for their own CSV tables by the docs alone.

The test reads ``docs/howto/own-data.md`` (and ``docs/howto/review-levels.md``, the levels to
review and what-if on the same tables), takes every code block marked with
``<!-- walkthrough -->`` in page order, and runs it in a fresh folder holding a copy of the tiny
example tables (``examples/data/``), as the page tells the reader to: shell blocks line by line
with ``bash``, Python blocks with this interpreter. The only change is quick MCMC settings for
``sbi-churn fit`` (options given twice: click keeps the last; the page itself shows the real
defaults), and the ``quick_jax_env`` fixture (``conftest.py``), which shares compiled code
between the commands and between sessions.
"""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "howto" / "own-data.md"
REVIEW_PAGE = ROOT / "docs" / "howto" / "review-levels.md"
MARK = "<!-- walkthrough -->"
SMALL_FIT = " --chains 1 --warmup 25 --draws 25 --max-tree-depth 4 --grid-skill 4 --grid-failures 8"
TIMEOUT = float(os.environ.get("SBI_CHURN_EXAMPLE_TIMEOUT", "600"))


def walkthrough_blocks(text: str) -> list[tuple[str, str]]:
    """``(language, code)`` of each fenced block that directly follows the marker."""
    pattern = re.escape(MARK) + r"\s*\n```(\w+)\n(.*?)\n```"
    return [(m.group(1), m.group(2)) for m in re.finditer(pattern, text, flags=re.S)]


def test_walkthrough_marks_shell_and_python_blocks_in_reading_order():
    blocks = walkthrough_blocks(PAGE.read_text())
    assert PAGE.read_text().count(MARK) == len(blocks)
    languages = [language for language, _ in blocks]
    assert set(languages) == {"bash", "python"} and languages[-1] == "python"
    commands = [line for lang, code in blocks if lang == "bash" for line in code.splitlines()]
    assert [c.split()[1] for c in commands] == [
        "validate",
        "validate",
        "features",
        "fit",
        "predict",
    ]


def test_the_tables_shown_on_the_page_are_the_first_rows_of_the_example_files():
    shown = re.findall(r"```text\n(level,.*?)\n```", PAGE.read_text(), flags=re.S)
    heads = []
    for name in ("runs.csv", "human.csv"):
        lines = (ROOT / "examples" / "data" / name).read_text().splitlines()
        heads.append("\n".join(lines[: len(shown[len(heads)].splitlines())]))
    assert shown == heads


def test_readme_points_newcomers_to_the_docs():
    assert "docs/" in (ROOT / "README.md").read_text()


def run_walkthrough(page: Path, tmp_path: Path, quick_jax_env: dict) -> list[str]:
    """Run a page's walkthrough blocks in ``tmp_path`` beside a copy of the example tables;
    the stdout of each command (each line of a shell block), in order."""
    (tmp_path / "examples").mkdir()
    for name in ("runs.csv", "human.csv"):
        (tmp_path / "examples" / "data").mkdir(exist_ok=True)
        (tmp_path / "examples" / "data" / name).write_bytes(
            (ROOT / "examples" / "data" / name).read_bytes()
        )
    env = {
        **quick_jax_env,
        "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
    }
    outputs = []
    for language, code in walkthrough_blocks(page.read_text()):
        if language == "bash":
            steps = [
                ["bash", "-c", line + (SMALL_FIT if line.startswith("sbi-churn fit ") else "")]
                for line in code.splitlines()
            ]
        else:
            steps = [[sys.executable, "-c", code]]
        for step in steps:
            result = subprocess.run(
                step, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=TIMEOUT
            )
            assert result.returncode == 0, f"{step[-1]}\n{result.stdout}\n{result.stderr[-3000:]}"
            outputs.append(result.stdout)
    return outputs


needs_numpyro = pytest.mark.skipif(
    importlib.util.find_spec("numpyro") is None
    or importlib.util.find_spec("sbi_churn.predictors.bayesian") is None,
    reason="the walkthrough fits the Bayesian model (numpyro)",
)


@needs_numpyro
def test_walkthrough_commands_give_predictions_for_the_example_csvs(tmp_path, quick_jax_env):
    outputs = run_walkthrough(PAGE, tmp_path, quick_jax_env)
    assert "valid runs table, 240 rows, 12 levels" in outputs[0]
    assert "valid human table, 9 rows" in outputs[1]
    assert (tmp_path / "features" / "features_ppo_F3.csv").is_file()
    assert (tmp_path / "fit" / "report.md").is_file()
    assert "(12 levels, 0 new)" in outputs[4]
    # The last block prints the three levels without telemetry with their intervals.
    rows = [line.split() for line in outputs[-1].splitlines()[1:]]
    assert [int(row[0]) for row in rows] == [10, 11, 12]
    for _, churn, lo, hi in ((r[0], *map(float, r[1:4])) for r in rows):
        assert 0 <= lo <= churn <= hi <= 1


def test_review_walkthrough_fits_from_runs_then_predicts_and_edits():
    blocks = walkthrough_blocks(REVIEW_PAGE.read_text())
    commands = [line for lang, code in blocks if lang == "bash" for line in code.splitlines()]
    assert [c.split()[1] for c in commands] == ["fit", "predict", "whatif", "whatif"]


@needs_numpyro
def test_review_walkthrough_lists_the_new_levels_and_what_if_answers(tmp_path, quick_jax_env):
    outputs = run_walkthrough(REVIEW_PAGE, tmp_path, quick_jax_env)
    review = tmp_path / "review"
    assert (review / "report.html").is_file() and (review / "levels_to_review.csv").is_file()
    # The Python block prints the three levels without telemetry, ranked.
    rows = [line.split() for line in outputs[2].splitlines()[1:]]
    assert sorted(int(row[2]) for row in rows) == [10, 11, 12]
    for folder in ("whatif-move", "whatif-easier"):
        assert (tmp_path / folder / "whatif.png").is_file()
    assert "Still playing after the last level: change" in outputs[3]
