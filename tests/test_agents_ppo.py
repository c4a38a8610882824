"""PPO: loss terms on hand-computed cases, masking, curiosity, checkpoints and resume."""

from __future__ import annotations

import json
import math
from dataclasses import asdict

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from sbi_churn.agents.checkpoint import (  # noqa: E402
    CheckpointError,
    PPOPolicy,
    export_policy,
    load_checkpoint,
)
from sbi_churn.agents.icm import ICM  # noqa: E402
from sbi_churn.agents.networks import MaskedCategorical  # noqa: E402
from sbi_churn.agents.ppo import PPOConfig, train_ppo  # noqa: E402
from sbi_churn.agents.ppo_losses import clipped_policy_loss, gae, value_loss  # noqa: E402
from sbi_churn.agents.vec_env import EnvSpec  # noqa: E402
from toy_game import TOY, make_toy_game, toy_observation  # noqa: E402

torch.set_num_threads(1)  # tiny networks: threads only add overhead on a shared machine


def test_gae_matches_the_recursion_by_hand_and_stops_at_episode_ends():
    rewards = torch.tensor([[1.0], [0.0], [2.0]])
    values = torch.tensor([[0.5], [0.4], [0.3]])
    dones = torch.tensor([[0.0], [1.0], [0.0]])
    adv, ret = gae(rewards, values, dones, torch.tensor([1.0]), gamma=0.9, lam=0.8)
    # t=2: 2 + 0.9*1.0 - 0.3 = 2.6; t=1 ends an episode: 0 - 0.4 = -0.4;
    # t=0: delta = 1 + 0.9*0.4 - 0.5 = 0.86, A = 0.86 + 0.9*0.8*(-0.4) = 0.572.
    assert adv[:, 0].tolist() == pytest.approx([0.572, -0.4, 2.6])
    assert ret[:, 0].tolist() == pytest.approx([1.072, 0.0, 2.9])


def test_clipped_objective_takes_the_pessimistic_term():
    # ratio 1.5 with A = +1 is clipped to 1.2 -> -1.2; ratio 0.5 with A = -1 is clipped to 0.8
    # -> +0.8 (the unclipped +0.5 is less pessimistic). Mean: -0.2.
    new = torch.log(torch.tensor([1.5, 0.5]))
    loss = clipped_policy_loss(new, torch.zeros(2), torch.tensor([1.0, -1.0]), clip=0.2)
    assert loss.item() == pytest.approx(-0.2)
    # Inside the trust region the loss is the plain surrogate -A * ratio.
    inside = clipped_policy_loss(
        torch.log(torch.tensor([1.1])), torch.zeros(1), torch.tensor([2.0]), 0.2
    )
    assert inside.item() == pytest.approx(-2.2)


def test_value_loss_clips_large_value_moves():
    # V moved 0 -> 2 with return 1: unclipped (2-1)^2 = 1, clipped (0.2-1)^2 = 0.64; max = 1.
    assert value_loss(torch.tensor([2.0]), torch.zeros(1), torch.ones(1), 0.2).item() == 0.5
    # V moved 0 -> 0.1 (inside the clip): both are 0.81.
    assert value_loss(torch.tensor([0.1]), torch.zeros(1), torch.ones(1), 0.2).item() == (
        pytest.approx(0.405)
    )
    assert value_loss(torch.tensor([3.0]), torch.zeros(1), torch.ones(1), None).item() == 2.0


def test_masked_categorical_never_samples_a_masked_action_and_has_their_entropy_zero():
    torch.manual_seed(0)
    logits = torch.randn(64, 1024) * 3
    mask = torch.rand(64, 1024) < 0.05
    mask[:, 7] = True
    dist = MaskedCategorical(logits, mask)
    samples = dist.sample((200,))
    assert mask.gather(1, samples.T).all()
    two = MaskedCategorical(torch.zeros(1, 4), torch.tensor([[True, False, True, False]]))
    assert two.entropy().item() == pytest.approx(math.log(2))
    assert torch.isfinite(two.log_prob(torch.tensor([0]))).all()


def _obs_batch(game, n):
    obs = toy_observation(game)
    image = torch.as_tensor(np.repeat(obs["image"][None], n, 0))
    vector = torch.as_tensor(np.repeat(obs["vector"][None], n, 0))
    return image, vector


def test_icm_reward_is_positive_for_novel_transitions_and_falls_as_they_repeat():
    torch.manual_seed(0)
    game = make_toy_game(3, seed=0)
    before = _obs_batch(game, 8)
    action = torch.full((8,), int(game.legal_actions()[0]))
    game.step(int(action[0]))
    after = _obs_batch(game, 8)
    icm = ICM((3, 5, 5), 2, 1024, "compact", feature_dim=32, strength=0.02)
    optimizer = torch.optim.Adam(icm.parameters(), lr=1e-3)
    rewards = []
    for _ in range(100):
        rewards.append(icm.intrinsic_reward(before, after, action).mean().item())
        loss = icm.loss(before, after, action)[0]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert rewards[0] > 0
    # The inverse loss first spreads the features out (the surprise rises), then the forward
    # model catches up and the repeated transition becomes unsurprising.
    assert rewards[-1] < 0.1 * rewards[0]
    assert rewards[-1] < 0.01 * max(rewards)
    # A transition it has not seen is more surprising than the one it learned.
    other = make_toy_game(9, seed=5)
    novel = icm.intrinsic_reward(_obs_batch(other, 8), after, action).mean().item()
    assert novel > rewards[-1]


TINY = dict(
    total_steps=128,
    buffer_size=64,
    horizon=32,
    minibatch_size=32,
    epochs=1,
    checkpoint_every=1,
    hidden=32,
    icm_feature_dim=16,
)


def test_training_writes_a_checkpoint_that_loads_with_weights_only_and_resumes(tmp_path):
    spec = EnvSpec(game=TOY, move_budget_multiplier=2.0)
    out = tmp_path / "ckpt"
    train_ppo(PPOConfig(**TINY), spec, [1, 2], out, progress=False)
    _, state = load_checkpoint(out)  # torch.load(weights_only=True) inside
    assert state["global_step"] == 128 and state["update"] == 2
    assert json.loads((out / "config.json").read_text())["config"]["curiosity_strength"] == 0.02
    assert (out / "curve.png").is_file()
    train_ppo(PPOConfig(**{**TINY, "total_steps": 192}), spec, [1, 2], out, progress=False)
    _, state = load_checkpoint(out)
    assert state["global_step"] == 192 and state["update"] == 3
    curve = (out / "curve.csv").read_text().strip().splitlines()
    assert [line.split(",")[0] for line in curve[1:]] == ["1", "2", "3"]

    # Resuming on another game (here another move budget) is refused, naming both.
    with pytest.raises(CheckpointError, match=r"move_budget_multiplier.*--fresh"):
        train_ppo(
            PPOConfig(**{**TINY, "total_steps": 256}),
            EnvSpec(game=TOY, move_budget_multiplier=1.0),
            [1, 2],
            out,
            progress=False,
        )
    assert load_checkpoint(out)[1]["update"] == 3  # untouched

    small = export_policy(out, tmp_path / "policy")
    assert set(load_checkpoint(small)[1]) == {"agent", "global_step", "update", "episodes"}
    policy = PPOPolicy(small)
    rng = np.random.default_rng(0)
    game = make_toy_game(4, seed=1)
    for _ in range(20):
        mask = game.action_mask()
        assert mask[policy.act(toy_observation(game), mask, rng)]


def test_config_defaults_are_the_papers():
    c = PPOConfig()
    assert (c.buffer_size, c.minibatch_size, c.horizon) == (10240, 1024, 1024)
    assert (c.learning_rate, c.gamma, c.gae_lambda, c.clip) == (3e-4, 0.99, 0.95, 0.2)
    assert (c.entropy_coef, c.curiosity_strength, c.n_envs) == (0.005, 0.02, 10)
    assert EnvSpec().move_budget_multiplier == 4.0


def test_the_committed_ladder_policy_loads_and_taps_only_valid_targets():
    pytest.importorskip("pymunk")
    from pathlib import Path

    import sbi_churn.agents as agents
    from sbi_churn.agents.players import AgentSpec, make_game, observe

    folder = Path(agents.__file__).parent / "checkpoints" / "ppo_ladder"
    policy = PPOPolicy(folder)
    spec = AgentSpec("ppo", checkpoint=str(folder))
    game = make_game(spec, level=3, seed=0, fidelity="planning")
    rng = np.random.default_rng(0)
    for _ in range(5):
        if game.done:
            break
        mask = game.action_mask()
        action = policy.act(observe(spec, game, policy.obs_mode), mask, rng)
        assert mask[action]
        game.step(action)


def test_train_ppo_command_records_its_options_in_the_checkpoint(tmp_path):
    pytest.importorskip("pymunk")
    from click.testing import CliRunner

    from sbi_churn.cli import main

    out = tmp_path / "ckpt"
    args = ["train-ppo", "--out", str(out), "--levels", "1", "--steps", "32"]
    args += ["--buffer-size", "32", "--horizon", "16", "--minibatch-size", "16"]
    args += ["--learning-rate", "0.001", "--fidelity", "planning"]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    meta = json.loads((out / "config.json").read_text())
    assert meta["config"]["learning_rate"] == 0.001 and meta["config"]["policy_head"] == "spatial"
    assert meta["env"]["move_budget_multiplier"] == 1.0  # the human limit, by default
    assert meta["image_shape"] == [12, 16, 16] and meta["vector_dim"] == 20


def test_a_policy_of_the_old_observation_layout_is_refused_in_one_error(tmp_path):
    pytest.importorskip("pymunk")
    from sbi_churn.agents.checkpoint import build_agent, save_checkpoint
    from sbi_churn.agents.players import AgentSpec, play_run

    # The layout before the goal panel: 11 grid channels, a vector of 12.
    meta = {
        "config": {**asdict(PPOConfig()), "policy_head": "dense"},
        "env": EnvSpec().to_dict(),
        "levels": [],
        "image_shape": [11, 16, 16],
        "vector_dim": 12,
        "n_actions": 1024,
    }
    save_checkpoint(tmp_path / "old", meta, {"agent": build_agent(meta).state_dict()})
    spec = AgentSpec("ppo", checkpoint=str(tmp_path / "old"))
    with pytest.raises(CheckpointError, match=r"\(11, 16, 16\) \+ vector 12.*train-ppo"):
        play_run(spec, level=1, seed=0)
