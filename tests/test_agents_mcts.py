"""MCTS: finds a known win, keeps the chosen subtree, never peeks at the real game's draws."""

from __future__ import annotations

import numpy as np
import pytest
from sbi_churn.agents.mcts import MCTS, VARIANTS, MCTSConfig
from toy_game import TOY, ToyGame

# Row 0 is the bottom. The only sure win within 2 moves: tap the colour-1 pair in column 1; the
# 0 above it falls into row 0 and joins 0 0 0 0, which the second tap clears (goal: 4 zeros).
# Decoys: the 0-pair on the right (2 units now, then a win only if a spawn happens to be 0) and
# the colour-3 pair on the left (no progress).
WIN_BOARD = np.array(
    [
        [0, 1, 0, 0],
        [3, 1, 4, 8],
        [3, 0, 6, 7],
    ]
)


def _win_game(seed: int) -> ToyGame:
    return ToyGame(WIN_BOARD, seed=seed, move_budget=2, goal_units=4, n_colours=9)


@pytest.mark.parametrize("variant", ["mcts-vanilla", "mcts-myopic"])
def test_mcts_finds_the_known_winning_tap_sequence_on_a_tiny_level(variant):
    for seed in range(5):
        game = _win_game(seed)
        planner = MCTS(_win_game(0), VARIANTS[variant], seed=seed)
        first = planner.plan(game)
        assert game.tap_cell(first)[1] == 1 and WIN_BOARD[game.tap_cell(first)] == 1
        while not game.done:
            action = planner.plan(game)
            game.step(action)
            planner.advance(action, game)
        assert game.passed and game.moves_used == 2


def test_random_play_rarely_wins_the_tiny_level():
    # The check above means something only if the level is not won by chance: one of three
    # first taps is right, so random play wins about a third of the time (plus spawn luck).
    rng = np.random.default_rng(0)
    wins = 0
    for seed in range(300):
        game = _win_game(seed)
        while not game.done:
            legal = game.legal_actions()
            game.step(int(legal[rng.integers(legal.size)]))
        wins += game.passed
    rate = wins / 300
    assert rate < 0.5  # about 1/3 + (1/3)(1/9); 0.5 is > 5 standard errors (0.027) above


def test_subtree_reuse_keeps_the_chosen_childs_statistics():
    board = np.random.default_rng(3).integers(0, 3, size=(5, 5))
    game = ToyGame(board, seed=1, move_budget=8, goal_units=12, n_colours=3)
    planner = MCTS(
        ToyGame(board, seed=0, move_budget=8, goal_units=12), MCTSConfig(iterations=60), seed=4
    )
    action = planner.plan(game)
    tree = planner.tree
    kids = tree.expanded_children(0)
    child = int(kids[tree.action[kids] == action][0])
    grandchildren = {
        int(tree.action[g]): (int(tree.visits[g]), float(tree.value_sum[g]))
        for g in tree.expanded_children(child)
    }
    visits, value = int(tree.visits[child]), float(tree.value_sum[child])

    game.step(action)
    planner.advance(action, game)
    new = planner.tree
    assert new.visits[0] == visits and new.value_sum[0] == pytest.approx(value)
    kept = {
        int(new.action[g]): (int(new.visits[g]), float(new.value_sum[g]))
        for g in new.expanded_children(0)
    }
    assert kept, "the real spawns removed every planned continuation; pick another seed"
    for a, stats in kept.items():
        assert stats == pytest.approx(grandchildren[a])
    # Children that are not legal in the real state are gone; the rest can still be expanded.
    assert set(new.legal[0].tolist()) == set(game.legal_actions().tolist())
    assert planner.plan(game) in set(game.legal_actions().tolist())


def test_planner_never_peeks_at_the_real_games_future_spawns():
    board = np.random.default_rng(7).integers(0, 3, size=(5, 5))
    choices, visit_counts = [], []
    for real_seed in (11, 12345):  # same state, different future draws of the real game
        real = ToyGame(board, seed=real_seed, move_budget=6, goal_units=10)
        planner = MCTS(
            ToyGame(board, seed=99, move_budget=6, goal_units=10), MCTSConfig(iterations=60), seed=5
        )
        choices.append(planner.plan(real))
        visit_counts.append(planner.tree.visits[: planner.tree.n].copy())
    assert choices[0] == choices[1]
    np.testing.assert_array_equal(visit_counts[0], visit_counts[1])


def test_planning_leaves_the_real_game_untouched():
    board = np.random.default_rng(2).integers(0, 3, size=(5, 5))
    real = ToyGame(board, seed=3, move_budget=6, goal_units=10)
    before = real.snapshot()
    MCTS(
        ToyGame(board, seed=0, move_budget=6, goal_units=10), MCTSConfig(iterations=30), seed=1
    ).plan(real)
    after = real.snapshot()
    np.testing.assert_array_equal(before.board, after.board)
    assert before.rng_state == after.rng_state and before.moves_used == after.moves_used


def test_the_four_variants_differ_only_by_rollout_policy_and_gamma():
    assert {(c.rollout_policy, c.gamma) for c in VARIANTS.values()} == {
        ("uniform", 1.0),
        ("drl", 1.0),
        ("uniform", 0.9),
        ("drl", 0.9),
    }
    for c in VARIANTS.values():
        assert (c.iterations, c.rollout_moves) == (200, 10)
        assert c.exploration == pytest.approx(2**0.5)


def test_drl_variants_sample_rollouts_from_a_ppo_policy(tmp_path):
    pytest.importorskip("torch")
    from sbi_churn.agents.players import AgentSpec, play_run
    from sbi_churn.agents.ppo import PPOConfig, untrained_checkpoint
    from sbi_churn.agents.vec_env import EnvSpec

    folder = untrained_checkpoint(tmp_path / "ppo", EnvSpec(game=TOY), 1, PPOConfig(hidden=16))
    spec = AgentSpec("mcts-drl-myopic", checkpoint=str(folder), game=TOY, mcts={"iterations": 10})
    row = play_run(spec, level=1, seed=3)
    assert row == {**play_run(spec, level=1, seed=3), "wall_s": row["wall_s"]}
    assert row["moves_used"] >= 1


@pytest.mark.parametrize(
    ("obs_mode", "policy_head"), [("compact", "dense"), ("compact", "spatial"), ("rgb", "dense")]
)
def test_numpy_policy_head_gives_torchs_logits(obs_mode, policy_head):
    torch = pytest.importorskip("torch")
    from sbi_churn.agents.networks import ActorCritic, NumpyPolicyHead

    shape = (12, 16, 16) if obs_mode == "compact" else (84, 84, 3)
    torch.manual_seed(0)
    agent = ActorCritic(
        shape, 20, 1024, hidden=32, obs_mode=obs_mode, policy_head=policy_head
    ).eval()
    for p in agent.parameters():  # orthogonal init leaves biases 0 and the head tiny
        p.data.normal_(0.0, 0.3)
    rng = np.random.default_rng(0)
    if obs_mode == "compact":
        image = rng.random(shape).astype(np.float32)
    else:
        image = rng.integers(0, 256, shape).astype(np.uint8)
    vector = rng.random(20).astype(np.float32)
    head = NumpyPolicyHead(agent)
    with torch.no_grad():
        expected = agent(torch.as_tensor(image)[None], torch.as_tensor(vector)[None])[0][0]
    got = head(image, vector)
    assert got.shape == (1024,) and got.dtype == np.float32
    # float32 sums in another order: agreement to a few ulps of the logits' scale
    np.testing.assert_allclose(
        got, expected.numpy(), rtol=1e-4, atol=1e-4 * float(expected.abs().max())
    )


@pytest.mark.parametrize("channels", [12, 32])
def test_conv_layer_gives_the_per_output_im2col_products_bit_for_bit(channels):
    # The layer's im2col runs over the padded width (extra outputs per row, dropped). At the
    # ladder policy's shapes (16 x 16 grid, 12 or 32 channels in, 32 out, 3 x 3) each kept
    # output must still be exactly the per-output im2col product the layer computed before,
    # or the DRL planner's seeded runs would stop reproducing the recorded ones. (Bit
    # equality is BLAS's: each output one dot product over (c, i, j) alike, which OpenBLAS's
    # sgemm keeps at these shapes; at other sizes its edge kernels may round differently.)
    pytest.importorskip("torch")
    from sbi_churn.agents.networks import _Conv

    rng = np.random.default_rng(1)
    c, h, w, o, k, stride, pad = channels, 16, 16, 32, 3, 1, 1
    weight = rng.normal(size=(o, c, k, k)).astype(np.float32)
    bias = rng.normal(size=o).astype(np.float32)
    x = np.maximum(rng.normal(size=(c, h, w)), 0.0).astype(np.float32)
    padded = np.pad(x, ((0, 0), (pad, pad), (pad, pad)))
    ho, wo = (h + 2 * pad - k) // stride + 1, (w + 2 * pad - k) // stride + 1
    cols = np.ones((c * k * k + 1, ho * wo), dtype=np.float32)
    for ci in range(c):
        for i in range(k):
            for j in range(k):
                window = padded[ci, i : i + stride * ho : stride, j : j + stride * wo : stride]
                cols[(ci * k + i) * k + j] = window.reshape(-1)
    add = rng.normal(size=(o, ho * wo)).astype(np.float32)
    full = np.concatenate([weight.reshape(o, -1), bias[:, None]], axis=1)
    expected = np.maximum(full @ cols + add, 0.0).reshape(o, ho, wo)
    layer = _Conv(weight, bias, stride, pad)
    for _ in range(2):  # the second call reuses the layer's buffers
        np.testing.assert_array_equal(layer(x, add=add), expected)


def test_drl_rollout_policy_draws_the_taps_of_the_policys_tap_logits():
    # The rollout policy exponentiates the spatial head's cell logits before repeating them
    # to the taps: the same weights, so the same tap for the same generator state.
    pytest.importorskip("pymunk")
    pytest.importorskip("torch")
    from pathlib import Path

    from sbi_churn.agents.networks import NumpyPolicyHead
    from sbi_churn.agents.players import (
        AgentSpec,
        _masked_draw,
        _policy,
        drl_rollout_policy,
        observe,
    )
    from sbi_churn.env import BlastGame, ladder

    folder = Path(__file__).resolve().parents[1] / "agents" / "checkpoints" / "ppo_ladder"
    spec = AgentSpec("mcts-drl-myopic", checkpoint=str(folder))
    rollout = drl_rollout_policy(spec)
    policy = _policy(spec.checkpoint)
    head = NumpyPolicyHead(policy.agent)
    game = BlastGame(ladder()[59], seed=0)
    for _ in range(5):
        obs = observe(spec, game, policy.obs_mode)
        logits = head(obs["image"], obs["vector"]).astype(np.float64)
        cdf = np.exp(logits - logits.max()).cumsum()
        for seed in range(10):
            expected = _masked_draw(game, cdf, np.random.default_rng(seed))
            assert rollout(game, np.random.default_rng(seed)) == expected
        game.step(expected)
        if game.done:
            break


#: Decisions of the MCTS players on the blast game, recorded at c90ab15 (the planning fidelity
#: and search the benchmark's MCTS runs use): a speed change must leave them unchanged.
#: Both re-recorded with the crate fix (a blast removes only the crates it breaks).
GOLDEN_DECISIONS = {
    "mcts-vanilla": "d3160188485b61c69f0850e69cedd16d9fd70cdb68e06ca582d7c6cd59e03e86",
    # Re-recorded on 2026-12-17 with the retrained ladder policy (its rollouts changed).
    "mcts-drl-myopic": "b16147b328af4f7f06f83823d6546a48849efb8b1c6994eb90c26b49ad5ade37",
}


def _decisions_fingerprint(variant: str) -> str:
    import hashlib
    from dataclasses import replace

    pytest.importorskip("pymunk")
    from sbi_churn.agents.players import AgentSpec, drl_rollout_policy
    from sbi_churn.env import BlastGame, ladder

    config = replace(VARIANTS[variant], iterations=20)
    rollout = None
    if config.rollout_policy == "drl":
        pytest.importorskip("torch")
        from pathlib import Path

        folder = Path(__file__).resolve().parents[1] / "agents" / "checkpoints" / "ppo_ladder"
        spec = AgentSpec(variant, checkpoint=str(folder))
        rollout = drl_rollout_policy(spec)
    level = ladder()[29]
    game = BlastGame(level, seed=1)
    planner = MCTS(BlastGame(level, seed=2, fidelity="planning"), config, rollout, seed=3)
    h = hashlib.sha256()
    for _ in range(2):
        action = planner.plan(game)
        tree = planner.tree
        kids = tree.expanded_children(0)
        h.update(repr((action, tree.action[kids].tolist(), tree.visits[kids].tolist())).encode())
        h.update(tree.value_sum[kids].tobytes())
        game.step(action)
        planner.advance(action, game)
    return h.hexdigest()


@pytest.mark.parametrize("variant", sorted(GOLDEN_DECISIONS))
def test_mcts_decisions_on_the_blast_game_match_their_recorded_fingerprints(variant):
    assert _decisions_fingerprint(variant) == GOLDEN_DECISIONS[variant]


def test_without_the_compiled_kernels_the_drl_planner_decides_alike(monkeypatch):
    # The numpy fallback of the game's kernels (rejection draws included) plans the same.
    pytest.importorskip("pymunk")
    from sbi_churn.env import kernels

    monkeypatch.setattr(kernels, "AVAILABLE", False)
    assert _decisions_fingerprint("mcts-drl-myopic") == GOLDEN_DECISIONS["mcts-drl-myopic"]


def test_drl_rollout_draws_follow_the_policys_masked_softmax():
    # Rejection sampling from the unmasked softmax must give the masked softmax exactly.
    pytest.importorskip("pymunk")
    from sbi_churn.agents.players import _masked_draw
    from sbi_churn.env import BlastGame, ladder
    from scipy.stats import chisquare

    game = BlastGame(ladder()[59], seed=0)
    rng = np.random.default_rng(0)
    logits = rng.normal(0.0, 2.0, 1024)
    mask = game.action_mask()
    p = np.exp(logits - logits.max()) * mask
    p /= p.sum()
    cdf = np.cumsum(np.exp(logits - logits.max()))
    n = 20_000
    counts = np.bincount([_masked_draw(game, cdf, rng) for _ in range(n)], minlength=1024)
    assert counts[~mask].sum() == 0  # never a tap that misses every target
    big = p * n >= 5  # chi-square bins: taps expected 5+ times, the rest pooled
    observed = np.append(counts[big], counts[~big].sum())
    expected = np.append(p[big] * n, p[~big].sum() * n)
    assert chisquare(observed, expected).pvalue > 1e-3
