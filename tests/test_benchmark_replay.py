"""The committed skill plays replay exactly: the game and the human-like player have not drifted.

The bundled Human table was made from ``sbi_churn/data/benchmark/skill_plays``; any change to
the full-fidelity game or to the human-like policy that alters an outcome would silently
invalidate it. A few committed episodes are replayed from their seeds and must match.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("pymunk")

from sbi_churn.agents.human_like import HumanLikePlayer, HumanLikeSettings
from sbi_churn.env import BlastGame, ladder

BENCHMARK = Path(__file__).resolve().parents[1] / "sbi_churn" / "data" / "benchmark"


# Level 40, skill 0, episode 0 is one a booster's blast through a crate decides: it failed in 11
# moves while blasts removed crates without counting them, and passes in 6 since they count.
@pytest.mark.parametrize(
    ("level", "skill_index", "episode"), [(3, 0, 0), (12, 4, 1), (40, 4, 0), (48, 8, 2)]
)
def test_committed_skill_plays_replay_from_their_seeds(level, skill_index, episode):
    settings = json.loads((BENCHMARK / "skill_curves_settings.json").read_text())
    plays = pd.read_csv(BENCHMARK / "skill_plays" / f"plays_level_{level:03d}.csv")
    row = plays[(plays["skill_index"] == skill_index) & (plays["episode"] == episode)].iloc[0]
    player = HumanLikePlayer(float(row["skill"]), HumanLikeSettings(**settings["player"]))
    game = BlastGame(ladder()[level - 1], seed=int(row["seed"]), fidelity=settings["fidelity"])
    rng = np.random.default_rng(int(row["seed"]))
    while not game.done:
        game.step(player(game, rng))
    assert (bool(game.passed), game.moves_used) == (bool(row["passed"]), int(row["moves_used"]))
