"""Virtual humans: a cohort that plays the ladder and yields a Human table (our open benchmark).

The cohort (:mod:`.cohort`), players with richer churn behaviour than any predictor assumes,
works through the ladder given each level's pass probability as a function of skill; those
skill curves come from the human-like players of :mod:`sbi_churn.agents.human_like` and
:mod:`sbi_churn.agents.skill_curves`, which play the real game (extra ``game``). The data card
(:mod:`.card`) describes the bundled benchmark.
"""

from pathlib import Path

#: The bundled benchmark folder (Human table, Runs tables, data card) inside the package.
BUNDLED_DIR = Path(__file__).resolve().parents[1] / "data" / "benchmark"
