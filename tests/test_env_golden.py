"""Full-fidelity play is frozen: fixed levels, seeds and taps replay to recorded fingerprints.

The benchmark's skill plays and the AI runs were made at full fidelity; a change of the game
(or of the code's floating-point order) that alters any full-fidelity trajectory would make
them disagree with a rerun. Each fingerprint is the SHA-256 of every move's tap, reward,
``info`` and the board's arrays after it (positions as float64 bytes, kinds, colours, hit
points, booster directions, goal progress, the generator's state), and of the agent's
observations (84 x 84 RGB frame, compact grid, vector). They were recorded before the
speed work on the game (commit a031605). Bytes of floats are those of this machine's numpy
and pymunk builds: on another platform a mismatch may be rounding, not a changed game.

Planning fidelity may change by decision (it is only the planner's model of the game), but
not by accident: the MCTS runs of the benchmark were started on the planning fidelity of
commit e30e1c4, whose trajectories ``GOLDEN_PLANNING`` records. A change meant to alter
planning must say so and re-record them (run this file as a script).
"""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

pytest.importorskip("pymunk")
pytest.importorskip("gymnasium")

from sbi_churn.env import BlastGame, ladder
from sbi_churn.env.policies import goal_greedy_policy, random_policy
from sbi_churn.env.render import compact_grid, frame, vector

MOVES = 12


def _any_tap(game, rng):
    """A uniformly random tap of the 1 024, hits and misses alike (misses snap)."""
    return int(rng.integers(1024))


POLICIES = {"random": random_policy, "goal_greedy": goal_greedy_policy, "any_tap": _any_tap}

#: (level, game seed, policy) -> fingerprint of MOVES full-fidelity moves.
GOLDEN = {
    (1, 0, "random"): "afef6406b83ef32d5547afd34375d1e3e609edec51b666914d4065c3f8bf64d1",
    (30, 1, "goal_greedy"): "bfc1b2ea826c1934d04bbb0c063dc1a24fe29cae53e06031d4197deb924858e8",
    (77, 2, "random"): "490f302d5d7975e690a91c03364b4949c67029681437a5bd9e4a8de4d1d6915c",
    (77, 3, "any_tap"): "25aed8f69c3b4674b7dccfdb51d2973c2a7ef4c97a277f8ed7d502cca562ed58",
    (140, 4, "goal_greedy"): "ec5ef3ed4864f6a86bc3d663dd3adfba79f44c193363c9ea6178e3c5fee50692",
    (168, 5, "random"): "ff2cb8bcb9c8fb38fd28b128b30cd16099031944736a0b13ecf3400018929ce2",
    (120, 6, "any_tap"): "e51e0920d3cba4e2b83f523d8017a4a906333aa0c3414d5403316e28ff38b422",
}
#: Observations along one trajectory: (level, seed, policy) -> fingerprint. Re-recorded on
#: 2026-12-17 when the observation gained the goal panel (the compact grid's goal channel,
#: stretched over the playfield as the taps are, and the vector's wanted colours).
GOLDEN_OBS = {
    (60, 7, "goal_greedy"): "c80f203322cee43507aea845b00966d785f641eabe453aa82b70c3d74ad53de3"
}


def _board_bytes(game) -> list[bytes]:
    return [
        np.ascontiguousarray(a).tobytes()
        for a in (game.pos, game.kind, game.color, game.hp, game.aux, game.progress)
    ]


def _canon(info: dict) -> list:
    """``info`` as sorted (key, value) pairs of plain Python values (numpy scalars or Python
    ints of the same value fingerprint alike)."""
    out = []
    for k, v in sorted(info.items()):
        if isinstance(v, bool | np.bool_):
            v = bool(v)
        elif isinstance(v, int | np.integer):
            v = int(v)
        elif isinstance(v, float | np.floating):
            v = float(v)
        out.append((k, v))
    return out


#: Planning fidelity, recorded at e30e1c4 (3 steps of 1/20 s plus overflow steps).
GOLDEN_PLANNING = {
    (24, 8, "random"): "5f4c0e32e7c61c8dfc214c48805d6a81251461bd55d63cbba5541306fda7f6e3",
    (96, 9, "any_tap"): "ca3dc5a62ba9f50a6dfdc1ff1215a5ab6b1a5a2082b24941b7c4171280e6cc50",
    (140, 10, "goal_greedy"): "bcd21527ee76b520e8ae15557c5d96926b4aed9781bf2f882841347849d7c004",
}


def fingerprint(
    level_index: int, seed: int, policy: str, observe: bool = False, fidelity: str = "full"
) -> str:
    """SHA-256 of ``MOVES`` moves of ``policy`` at ``fidelity`` (see the module docstring)."""
    game = BlastGame(ladder()[level_index - 1], seed=seed, move_budget=10_000, fidelity=fidelity)
    rng = np.random.default_rng(1000 + seed)
    h = hashlib.sha256()
    for b in _board_bytes(game):
        h.update(b)
    for _ in range(MOVES):
        if game.done:
            break
        tap = POLICIES[policy](game, rng)
        reward, done, info = game.step(tap)
        h.update(repr((tap, float(reward), bool(done), _canon(info))).encode())
        for b in _board_bytes(game):
            h.update(b)
        h.update(repr(game.rng.bit_generator.state).encode())
        h.update(game.action_mask().tobytes())
        legal, items = game.legal_targets()
        for a in (legal, items, game.group_labels()):
            h.update(np.asarray(a, dtype=np.int64).tobytes())
        if observe:
            for a in (frame(game), compact_grid(game), vector(game)):
                h.update(a.tobytes())
    return h.hexdigest()


@pytest.mark.parametrize("key", sorted(GOLDEN))
def test_full_fidelity_trajectories_match_their_recorded_fingerprints(key):
    assert fingerprint(*key) == GOLDEN[key]


@pytest.mark.parametrize("key", sorted(GOLDEN_OBS))
def test_full_fidelity_observations_match_their_recorded_fingerprints(key):
    assert fingerprint(*key, observe=True) == GOLDEN_OBS[key]


@pytest.mark.parametrize("key", sorted(GOLDEN_PLANNING))
def test_planning_fidelity_trajectories_match_their_recorded_fingerprints(key):
    assert fingerprint(*key, fidelity="planning") == GOLDEN_PLANNING[key]


@pytest.mark.parametrize("fidelity", ["full", "planning"])
def test_taps_replayed_from_a_restored_snapshot_give_the_same_moves(fidelity):
    # A snapshot carries the labels and masks already computed; restoring it must not change
    # what the same taps do next.
    game = BlastGame(ladder()[76], seed=2, move_budget=10_000, fidelity=fidelity)
    rng = np.random.default_rng(3)
    for _ in range(3):
        game.step(random_policy(game, rng))
    game.legal_actions(), game.action_mask()  # computed before the snapshot, so carried
    snap = game.snapshot()
    taps, first = [], []
    for _ in range(4):
        taps.append(random_policy(game, rng))
        first.append((_canon(game.step(taps[-1])[2]), game.pos.copy()))
    game.restore(snap)
    for tap, (info, pos) in zip(taps, first, strict=True):
        assert _canon(game.step(tap)[2]) == info
        np.testing.assert_array_equal(game.pos, pos)


def test_without_the_compiled_kernels_the_game_replays_the_same_fingerprints(monkeypatch):
    # The numpy code the kernels replace is the fallback where numba is missing: same game.
    from sbi_churn.env import kernels

    monkeypatch.setattr(kernels, "AVAILABLE", False)
    for key in [(140, 4, "goal_greedy"), (77, 3, "any_tap")]:
        assert fingerprint(*key) == GOLDEN[key]
    key = (140, 10, "goal_greedy")
    assert fingerprint(*key, fidelity="planning") == GOLDEN_PLANNING[key]


if __name__ == "__main__":  # prints the tables to paste above when a change is intended
    for key in GOLDEN:
        print(f"    {key!r}: {fingerprint(*key)!r},")
    for key in GOLDEN_OBS:
        print(f"    {key!r}: {fingerprint(*key, observe=True)!r},")
    for key in GOLDEN_PLANNING:
        print(f"    {key!r}: {fingerprint(*key, fidelity='planning')!r},")
