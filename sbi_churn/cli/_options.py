"""Click options shared by the commands that run NUTS (``fit``, ``forecast``), that review
new levels (``forecast``, ``predict``) and that play the game."""

from __future__ import annotations

import functools

import click


class ScalePrecision(click.ParamType):
    """A positive number or ``pilot`` (``--scale-precision``)."""

    name = "NUMBER|pilot"

    def convert(self, value, param, ctx):
        if value is None:
            return None
        from ..predictors.bayesian import check_scale_precision
        from ..tables.errors import SbiChurnError

        try:
            return check_scale_precision(value)
        except SbiChurnError:
            self.fail(f"{value!r} is neither a positive number nor 'pilot'", param, ctx)


def stacked(options: list):
    """One decorator applying click ``options`` in order (the first is listed first)."""

    def decorate(command):
        for option in reversed(options):
            command = option(command)
        return command

    return decorate


def _gathered(options: list, key: str, build):
    """``options`` whose values reach the command as one argument ``key``, ``build(values)``
    of the values by option name (the command's other arguments pass through)."""

    def decorate(command):
        # The options' own parameter names (click's, from the flags), read off a bare function.
        names = [param.name for param in stacked(options)(lambda: None).__click_params__]

        @functools.wraps(command)
        def gathered(*args, **kwargs):
            kwargs[key] = build({name: kwargs.pop(name) for name in names})
            return command(*args, **kwargs)

        return stacked(options)(gathered)

    return decorate


def sampler_options(warmup: int, draws: int):
    """``--chains --warmup --draws --seed --target-accept --max-tree-depth --scale-precision
    --residual-centre``, with the command's own warm-up and draw defaults, given to the
    command as one ``sampler`` argument, a
    :class:`~sbi_churn.predictors.settings.SamplerSettings`."""
    options = [
        click.option("--chains", type=click.IntRange(min=1), default=4, show_default=True),
        click.option("--warmup", type=click.IntRange(min=1), default=warmup, show_default=True),
        click.option("--draws", type=click.IntRange(min=1), default=draws, show_default=True),
        click.option("--seed", type=int, default=0, show_default=True),
        click.option(
            "--target-accept",
            type=click.FloatRange(0, 1, min_open=True, max_open=True),
            default=0.85,
            show_default=True,
            help="NUTS target acceptance; raise it (0.95) if the fit reports divergences.",
        ),
        click.option(
            "--max-tree-depth",
            type=click.IntRange(min=1),
            default=8,
            show_default=True,
            help="NUTS tree depth cap (at most 2^depth - 1 leapfrog steps a draw); a low cap "
            "makes a quick rough fit.",
        ),
        click.option(
            "--scale-precision",
            type=ScalePrecision(),
            default=None,
            help="kappa_0 of the observed levels' residual scale (default 100), or 'pilot' to "
            "take it from a short pilot run: the same model, better geometry when the pass "
            "precision is far from 100 (the pilot can double the fit time). Try it if the fit "
            "diverges and pass_precision is far from 100.",
        ),
        click.option(
            "--residual-centre",
            type=click.Choice(["none", "pilot"]),
            default="none",
            show_default=True,
            callback=lambda ctx, param, value: None if value == "none" else value,
            help="'pilot': sample the observed levels' residuals centred where a short pilot "
            "run puts them, with widths that follow the sampled pass precision (the same "
            "model; replaces --scale-precision). With --target-accept 0.95 the fit of choice "
            "when the default diverges or its pass_precision ESS is low; the pilot adds a "
            "compile and 150 iterations.",
        ),
    ]

    def build(values):
        from ..predictors.settings import SamplerSettings

        return SamplerSettings(**values)

    return _gathered(options, "sampler", build)


def grid_options():
    """``--grid-skill --grid-failures``, given to the command as one ``grid`` argument, a
    :class:`~sbi_churn.population.typegrid.TypeGrid`."""
    from ..population.typegrid import DEFAULT_GRID, TypeGrid

    options = [
        click.option(
            "--grid-skill",
            type=click.IntRange(min=2),
            default=DEFAULT_GRID.n_skill,
            show_default=True,
            help="Skill quadrature points of the player-type grid.",
        ),
        click.option(
            "--grid-failures",
            type=click.IntRange(min=1),
            default=DEFAULT_GRID.max_failures,
            show_default=True,
            help="Most failed attempts a player type tolerates on the grid.",
        ),
    ]

    def build(values):
        return TypeGrid(values["grid_skill"], values["grid_failures"])

    return _gathered(options, "grid", build)


def review_options():
    """``--churn-threshold --pass-threshold``: where a new level counts as one to review."""
    options = [
        click.option(
            "--churn-threshold",
            type=click.FloatRange(0, 1, min_open=True, max_open=True),
            default=None,
            help="Levels to review: a churn rate above this is high (default: the released "
            "levels' 90th percentile churn).",
        ),
        click.option(
            "--pass-threshold",
            type=click.FloatRange(0, 1, min_open=True, max_open=True),
            default=None,
            help="Levels to review: a pass rate below this is low (default: the released "
            "levels' 10th percentile pass rate).",
        ),
    ]

    return stacked(options)


# ---- options of the commands that play the game (playtest, table2, train-ppo) ----------------
FIDELITY = click.Choice(["full", "planning"])


def checkpoint_option(*, required: bool, help: str):
    """``--checkpoint DIR``: a PPO checkpoint folder."""
    return click.option(
        "--checkpoint",
        type=click.Path(file_okay=False),
        required=required,
        default=None,
        help=help,
    )


def levels_folder_option():
    """``--levels-folder DIR``: another ladder instead of the committed one."""
    return click.option(
        "--levels-folder",
        type=click.Path(file_okay=False),
        default=None,
        help="Folder of level_NNN.json files to use instead of the committed ladder.",
    )


def fidelity_option(name: str = "--fidelity", *, default: str = "full", help: str | None = None):
    """``--fidelity`` or ``--planning-fidelity``: the physics of the game or of the planner."""
    return click.option(name, type=FIDELITY, default=default, show_default=True, help=help)


def iterations_option():
    """``--iterations N``: MCTS iterations per move."""
    return click.option(
        "--iterations",
        type=click.IntRange(min=1),
        default=None,
        help="MCTS iterations per move (default: the paper's 200).",
    )


def backend_options(workers_help: str = "Local worker processes."):
    """``--workers --backend --address``: where the runs are played."""
    options = [
        click.option(
            "--workers",
            type=click.IntRange(min=1),
            default=1,
            show_default=True,
            help=workers_help,
        ),
        click.option(
            "--backend", type=click.Choice(["local", "ray"]), default="local", show_default=True
        ),
        click.option("--address", default=None, help="Ray cluster address (with --backend ray)."),
    ]

    return stacked(options)
