"""``sbi-churn train-ppo``: train the PPO player (with ICM curiosity) and checkpoint it."""

from __future__ import annotations

import click

from ._extras import require_agents
from ._options import (
    count_option,
    fidelity_option,
    levels_folder_option,
    levels_option,
    out_option,
    seed_option,
)
from ._progress import quiet


@click.command("train-ppo")
@out_option("Checkpoint folder (model.pt, config.json, curve.csv, curve.png).")
@levels_option(
    "Levels sampled per episode; one level trains the paper's per-level policy.", default="1-168"
)
@count_option("--steps", default=None, help="Total env steps (default: PPOConfig.total_steps).")
@click.option(
    "--obs-mode",
    type=click.Choice(["compact", "rgb"]),
    default="compact",
    show_default=True,
    help="Observation: the compact grid or the paper's 84x84 RGB.",
)
@count_option("--workers", default=0, help="Env subprocesses (0: in this process).", least=0)
@count_option("--buffer-size", default=None)
@count_option("--horizon", default=None)
@count_option("--minibatch-size", default=None)
@click.option(
    "--learning-rate",
    type=click.FloatRange(min=0, min_open=True),
    default=None,
    help="Initial learning rate, decayed linearly to 0 (default: the paper's 3e-4).",
)
@click.option(
    "--move-multiplier",
    type=click.FloatRange(min=0, min_open=True),
    default=1.0,
    show_default=True,
    help="Move budget while training, as a multiple of the human limit. The paper gave its "
    "agent 4, but on our ladder uniformly random taps pass 99 % of runs within 4 x the moves, "
    "which leaves no pass/fail signal to learn from; at 1 they pass 18 %.",
)
@click.option(
    "--policy-head",
    type=click.Choice(["auto", "dense", "spatial"]),
    default="auto",
    show_default=True,
    help="Tap logits from the grid cell by cell (spatial; auto picks it for the compact "
    "view) or from a dense layer on the encoder's features (dense; the RGB view's).",
)
@levels_folder_option()
@fidelity_option(help="Physics fidelity of the training game.")
@seed_option()
@count_option("--threads", default=1, help="Torch threads.")
@click.option("--fresh", is_flag=True, help="Start over instead of resuming from --out.")
def train(
    out,
    levels,
    steps,
    obs_mode,
    workers,
    buffer_size,
    horizon,
    minibatch_size,
    learning_rate,
    move_multiplier,
    policy_head,
    levels_folder,
    fidelity,
    seed,
    threads,
    fresh,
) -> None:
    """Train one PPO policy across LEVELS (paper hyperparameters), resuming from OUT."""
    require_agents("Training PPO")
    from sbi_churn.agents.ppo import PPOConfig, train_ppo
    from sbi_churn.agents.runner import parse_levels
    from sbi_churn.agents.vec_env import EnvSpec

    overrides = {
        "total_steps": steps,
        "buffer_size": buffer_size,
        "horizon": horizon,
        "minibatch_size": minibatch_size,
        "learning_rate": learning_rate,
    }
    config = PPOConfig(
        n_workers=workers,
        seed=seed,
        torch_threads=threads,
        policy_head=policy_head,
        **{k: v for k, v in overrides.items() if v is not None},
    )
    env = EnvSpec(
        obs_mode=obs_mode,
        fidelity=fidelity,
        move_budget_multiplier=move_multiplier,
        levels_folder=levels_folder,
    )
    path = train_ppo(config, env, parse_levels(levels), out, resume=not fresh, progress=not quiet())
    click.echo(f"{path}: checkpoint written (curve in {path / 'curve.png'}).")
