"""Click options shared by the commands that run NUTS (``fit``, ``forecast``)."""

from __future__ import annotations

import click


def nuts_options(warmup: int, draws: int):
    """``--chains --warmup --draws --seed``, with the command's own warm-up and draw defaults."""
    options = [
        click.option("--chains", type=click.IntRange(min=1), default=4, show_default=True),
        click.option("--warmup", type=click.IntRange(min=1), default=warmup, show_default=True),
        click.option("--draws", type=click.IntRange(min=1), default=draws, show_default=True),
        click.option("--seed", type=int, default=0, show_default=True),
    ]

    def decorate(command):
        for option in reversed(options):
            command = option(command)
        return command

    return decorate
