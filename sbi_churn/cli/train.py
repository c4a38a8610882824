"""``sbi-churn train-ppo``: train the PPO player (with ICM curiosity) and checkpoint it."""

from __future__ import annotations

import click

from ._options import fidelity_option, levels_folder_option
from ._progress import quiet


@click.command("train-ppo")
@click.option(
    "--out",
    type=click.Path(file_okay=False),
    required=True,
    help="Checkpoint folder (model.pt, config.json, curve.csv, curve.png).",
)
@click.option(
    "--levels",
    default="1-168",
    show_default=True,
    help="Levels sampled per episode; one level trains the paper's per-level policy.",
)
@click.option(
    "--steps",
    type=click.IntRange(min=1),
    default=None,
    help="Total env steps (default: PPOConfig.total_steps).",
)
@click.option(
    "--obs-mode",
    type=click.Choice(["compact", "rgb"]),
    default="compact",
    show_default=True,
    help="Observation: the compact grid or the paper's 84x84 RGB.",
)
@click.option(
    "--workers",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="Env subprocesses (0: in this process).",
)
@click.option("--buffer-size", type=click.IntRange(min=1), default=None)
@click.option("--horizon", type=click.IntRange(min=1), default=None)
@click.option("--minibatch-size", type=click.IntRange(min=1), default=None)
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
@click.option("--seed", type=int, default=0, show_default=True)
@click.option(
    "--threads", type=click.IntRange(min=1), default=1, show_default=True, help="Torch threads."
)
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
    from ..tables.errors import require

    # torch first: the agents extra brings the game too, so one install fixes both.
    require("torch", "agents", "Training PPO")
    require("pymunk", "game", "Training PPO")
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
