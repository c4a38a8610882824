"""Click options that more than one command declares, each defined once: the tables and
folders a command reads and writes, the settings of the studies and of NUTS (``fit``,
``forecast``, ``evaluate``, ``reproduce``), the review of new levels (``forecast``,
``predict``) and the options of the commands that play the game; and the factories the
commands build their own options from (:func:`count_option`, :func:`stacked`)."""

from __future__ import annotations

import functools

import click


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


# ---- the tables and folders a command reads and writes -----------------------------------------
FILE = click.Path(dir_okay=False)
FOLDER = click.Path(file_okay=False)
FEATURE_SET = click.Choice(["F16", "F20", "F3", "F3P"])


def features_option(help: str):
    """``--features PATH``: a Features table."""
    return click.option("--features", "features_path", type=FILE, default=None, help=help)


def runs_tables_option(help: str):
    """``--runs PATH`` (repeatable): Runs tables, read as one."""
    return click.option("--runs", "runs_paths", multiple=True, type=FILE, help=help)


def human_option(help: str | None = None, *, required: bool = False):
    """``--human PATH``: a Human table."""
    if required:
        return click.option("--human", "human_path", type=FILE, required=True, help=help)
    return click.option("--human", "human_path", type=FILE, default=None, help=help)


def out_option(help: str = "Output folder.", *, default: str | None = None):
    """``--out DIR``: the output folder, required where the command has no ``default``."""
    if default is None:
        return click.option("--out", type=FOLDER, required=True, help=help)
    return click.option("--out", type=FOLDER, default=default, show_default=True, help=help)


def agent_option(help: str, default: str | None = None):
    """``--agent NAME``: whose runs give the features."""
    return click.option("--agent", default=default, show_default=default is not None, help=help)


def agents_option(help: str):
    """``--agent NAME`` (repeatable): the agents whose runs give features."""
    return click.option("--agent", "agents", multiple=True, help=help)


def feature_set_option(*names: str, default: str | None = None, help: str | None = None):
    """``--feature-set`` (or the ``names`` given, e.g. ``"--set", "feature_set"``): one of
    F16, F20, F3, F3P."""
    return click.option(
        *(names or ("--feature-set",)),
        type=FEATURE_SET,
        default=default,
        show_default=default is not None,
        help=help,
    )


def feature_sets_option():
    """``--set NAME`` (repeatable): the feature sets to compute."""
    return click.option(
        "--set",
        "feature_sets",
        multiple=True,
        type=FEATURE_SET,
        help="Feature set (repeatable; default: F16, F3, F3P).",
    )


def n_levels_option(help: str):
    """``--levels N``: the length of the level sequence (as ``n_levels``)."""
    return click.option("--levels", "n_levels", type=click.IntRange(min=1), default=None, help=help)


def levels_option(help: str, default: str | None = None):
    """``--levels TEXT``: which levels to play, e.g. ``1-168`` or ``3,7-9``."""
    return click.option("--levels", default=default, show_default=default is not None, help=help)


def format_option():
    """``--format csv|parquet``: the format of the tables written."""
    return click.option("--format", "fmt", type=click.Choice(["csv", "parquet"]), default="csv")


# ---- the settings of the studies and of the predictors -------------------------------------------
PROBABILITY = click.FloatRange(0, 1, min_open=True, max_open=True)


def count_option(*names: str, default: int | None, help: str | None = None, least: int = 1):
    """``names`` (the flag, and the parameter's name where it is another): a whole number of
    at least ``least``; its ``default``, where it has one, shown."""
    return click.option(
        *names,
        type=click.IntRange(min=least),
        default=default,
        show_default=default is not None,
        help=help,
    )


def seed_option(default: int = 0, help: str | None = None):
    """``--seed N``."""
    return click.option("--seed", type=int, default=default, show_default=True, help=help)


def folds_option():
    """``--folds K``: the folds of the cross-validation over levels."""
    return count_option("--folds", default=5, least=2)


def last_fit_level_option(help: str, default: int | None = None):
    """``--last-fit-level N``: the last level whose telemetry is fitted."""
    return count_option("--last-fit-level", default=default, help=help)


def position_trend_option(help: str, *, default: bool):
    """``--position-trend/--no-position-trend``: a linear trend of the difficulty in the level's
    position."""
    return click.option(
        "--position-trend/--no-position-trend", default=default, show_default=True, help=help
    )


def compare_option(help: str, *, default: str):
    """``--compare NAMES``: the paper's point predictors to fit beside the Bayesian model."""
    return click.option("--compare", default=default, show_default=True, help=help)


def extended_options():
    """``--extended-seeds --extended-players --extended-evaluations``: the extended predictor's
    optimiser budget."""
    options = [
        count_option("--extended-seeds", default=5),
        count_option("--extended-players", default=3000, least=10),
        count_option("--extended-evaluations", default=300),
    ]

    return stacked(options)


def sampler_options(warmup: int, draws: int):
    """``--chains --warmup --draws --seed --target-accept --max-tree-depth``, with the
    command's own warm-up and draw defaults, given to the command as one ``sampler`` argument, a
    :class:`~sbi_churn.predictors.settings.SamplerSettings`."""
    options = [
        count_option("--chains", default=4),
        count_option("--warmup", default=warmup),
        count_option("--draws", default=draws),
        seed_option(),
        click.option(
            "--target-accept",
            type=PROBABILITY,
            default=0.85,
            show_default=True,
            help="NUTS target acceptance; raise it (0.95) if the fit reports divergences.",
        ),
        count_option(
            "--max-tree-depth",
            default=8,
            help="NUTS tree depth cap (at most 2^depth - 1 leapfrog steps a draw); a low cap "
            "makes a quick rough fit.",
        ),
    ]

    def build(values):
        from ..predictors.settings import SamplerSettings

        return SamplerSettings(**values)

    return _gathered(options, "sampler", build)


def bayesian_options():
    """``--bayesian-chains --bayesian-warmup --bayesian-draws --bayesian-target-accept``: the
    NUTS settings of ``evaluate``'s Bayesian fits, given to the command as one ``bayesian``
    argument, a :class:`~sbi_churn.predictors.settings.SamplerSettings`."""
    options = [
        count_option(
            "--bayesian-chains",
            default=4,
            help="NUTS chains of each Bayesian fit (with --predictor bayesian).",
        ),
        count_option("--bayesian-warmup", default=1000),
        count_option("--bayesian-draws", default=1000),
        click.option("--bayesian-target-accept", type=PROBABILITY, default=0.85, show_default=True),
    ]

    def build(values):
        from ..predictors.settings import SamplerSettings

        return SamplerSettings(**{k.removeprefix("bayesian_"): v for k, v in values.items()})

    return _gathered(options, "bayesian", build)


def grid_options():
    """``--grid-skill --grid-failures``, given to the command as one ``grid`` argument, a
    :class:`~sbi_churn.population.typegrid.TypeGrid`."""
    from ..population.typegrid import DEFAULT_GRID, TypeGrid

    options = [
        count_option(
            "--grid-skill",
            default=DEFAULT_GRID.n_skill,
            help="Skill quadrature points of the player-type grid.",
            least=2,
        ),
        count_option(
            "--grid-failures",
            default=DEFAULT_GRID.max_failures,
            help="Most failed attempts a player type tolerates on the grid (attempts after the "
            f"first {DEFAULT_GRID.exact_attempts} are represented in blocks).",
        ),
    ]

    def build(values):
        return TypeGrid(values["grid_skill"], values["grid_failures"])

    return _gathered(options, "grid", build)


def _threshold_option(flag: str, help: str):
    """``flag``: a rate strictly between 0 and 1, no default."""
    return click.option(flag, type=PROBABILITY, default=None, help=help)


def review_options():
    """``--churn-threshold --pass-threshold``: where a new level counts as one to review."""
    options = [
        _threshold_option(
            "--churn-threshold",
            "Levels to review: a churn rate above this is high (default: the released "
            "levels' 90th percentile churn).",
        ),
        _threshold_option(
            "--pass-threshold",
            "Levels to review: a pass rate below this is low (default: the released "
            "levels' 10th percentile pass rate).",
        ),
    ]

    return stacked(options)


# ---- options of the commands that play the game (playtest, table2, train-ppo, benchmark) -----
FIDELITY = click.Choice(["full", "planning"])


def checkpoint_option(*, required: bool, help: str):
    """``--checkpoint DIR``: a PPO checkpoint folder."""
    if required:  # no default beside it: click then refuses a command line that lacks it
        return click.option("--checkpoint", type=FOLDER, required=True, help=help)
    return click.option("--checkpoint", type=FOLDER, default=None, help=help)


def levels_folder_option():
    """``--levels-folder DIR``: another ladder instead of the committed one."""
    return click.option(
        "--levels-folder",
        type=FOLDER,
        default=None,
        help="Folder of level_NNN.json files to use instead of the committed ladder.",
    )


def fidelity_option(name: str = "--fidelity", *, default: str = "full", help: str | None = None):
    """``--fidelity`` or ``--planning-fidelity``: the physics of the game or of the planner."""
    return click.option(name, type=FIDELITY, default=default, show_default=True, help=help)


def planning_fidelity_option():
    """``--planning-fidelity``: the physics of the MCTS simulator."""
    return fidelity_option(
        "--planning-fidelity", default="planning", help="Physics fidelity of the MCTS simulator."
    )


def iterations_option():
    """``--iterations N``: MCTS iterations per move."""
    return count_option(
        "--iterations", default=None, help="MCTS iterations per move (default: the paper's 200)."
    )


def workers_option(help: str | None = None):
    """``--workers N``: local worker processes."""
    return count_option("--workers", default=1, help=help)


def backend_options(workers_help: str = "Local worker processes."):
    """``--workers --backend --address``: where the runs are played."""
    options = [
        workers_option(workers_help),
        click.option(
            "--backend", type=click.Choice(["local", "ray"]), default="local", show_default=True
        ),
        click.option("--address", default=None, help="Ray cluster address (with --backend ray)."),
    ]

    return stacked(options)
