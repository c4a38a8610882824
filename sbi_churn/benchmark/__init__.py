"""The virtual-human benchmark: our open stand-in for private player telemetry.

Human-like players (:mod:`.human_like`) play the real game with a bounded-rational policy unlike
the AI agents; Monte-Carlo play on a grid of skills gives each level's pass probability as a
function of skill (:mod:`.skill_curves`); a cohort of players with richer churn behaviour than
any predictor assumes works through the ladder (:mod:`.cohort`) and yields the Human table.
Only :mod:`.cohort` belongs to the statistics core; the other modules need the ``game`` extra.
"""

from pathlib import Path

#: The bundled benchmark folder (Human table, Runs tables, data card) inside the package.
BUNDLED_DIR = Path(__file__).resolve().parents[1] / "data" / "benchmark"
