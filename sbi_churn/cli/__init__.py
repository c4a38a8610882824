"""The ``sbi-churn`` command line.

Each subcommand lives in a module of its own under :mod:`sbi_churn.cli` and is imported only
when it runs, so ``sbi-churn --help`` stays fast and a subcommand that needs an optional extra
(the game, torch, ray) costs nothing to the others. To add one, write the module and add a line
to :data:`SUBCOMMANDS`.
"""

from __future__ import annotations

import importlib
import warnings

import click

from ..tables.errors import SbiChurnError, SbiChurnWarning

__all__ = ["SUBCOMMANDS", "main"]

#: subcommand name -> ("module under sbi_churn.cli", "click command attribute", "one-line help")
SUBCOMMANDS: dict[str, tuple[str, str, str]] = {
    "forecast": (
        "forecast",
        "forecast",
        "The main job: fit on released levels, forecast new ones with intervals, report.",
    ),
    "validate": (
        "validate",
        "validate",
        "Check a Runs, Human or Features table against its contract.",
    ),
    "ladder": ("ladder", "ladder", "Generate the level ladder; render a contact sheet of levels."),
    "playtest": ("playtest", "playtest", "Let an AI player play levels many times; write Runs."),
    "train-ppo": ("train", "train", "Train the PPO player (ICM curiosity); checkpoint it."),
    "table2": ("table2", "table2", "The paper's Table 2: MCTS variants and PPO, hardest levels."),
    "features": ("features", "features", "Per-level F16/F20/F3/F3P features from a Runs table."),
    "evaluate": ("evaluate", "evaluate", "Cross-validate predictors as in the paper (Table 1)."),
    "reproduce": ("reproduce", "reproduce", "The paper's Tables 1-2, Figures 2-5 and findings."),
    "fit": ("fit", "fit", "Fit the Bayesian population model; posterior, predictions, report."),
    "predict": ("predict", "predict", "Rates with intervals for new levels from a stored fit."),
    "whatif": (
        "whatif",
        "whatif",
        "Move, remove, insert or change levels on a stored fit; the churn change downstream.",
    ),
    "diagnose": ("diagnose", "diagnose", "R-hat, ESS, divergences, E-BFMI, LOO of a posterior."),
    "benchmark": (
        "benchmark",
        "benchmark",
        "Build the virtual-human benchmark: skill curves, cohort, Human table.",
    ),
}


class _LazyGroup(click.Group):
    """A click group whose subcommands are imported on first use."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(SUBCOMMANDS)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in SUBCOMMANDS:
            return None
        module, attr, _ = SUBCOMMANDS[name]
        return getattr(importlib.import_module(f"{__name__}.{module}"), attr)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        # Short help from the registry, so --help imports no subcommand module.
        rows = [(name, SUBCOMMANDS[name][2]) for name in self.list_commands(ctx)]
        with formatter.section("Commands"):
            formatter.write_dl(rows)

    def invoke(self, ctx: click.Context):
        try:
            with warnings.catch_warnings():
                warnings.showwarning = _WarningPrinter()
                return super().invoke(ctx)
        except SbiChurnError as exc:
            # Errors meant for people: one line, no traceback.
            raise click.ClickException(str(exc)) from None


class _WarningPrinter:
    """The package's own warnings as one ``Warning:`` line on stderr, each message once (every
    predictor of a command fits the same design and would repeat its warning); others as
    Python prints them."""

    def __init__(self) -> None:
        self.seen: set[str] = set()

    def __call__(self, message, category, filename, lineno, file=None, line=None) -> None:
        if not issubclass(category, SbiChurnWarning):
            click.echo(warnings.formatwarning(message, category, filename, lineno, line), err=True)
        elif str(message) not in self.seen:
            self.seen.add(str(message))
            click.echo(f"Warning: {message}", err=True)


def _version() -> str:
    from .. import __version__

    return __version__


@click.group(cls=_LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(version=_version(), prog_name="sbi-churn")
@click.option(
    "--quiet",
    "-q",
    is_flag=True,
    help="No progress bars (for scripts and logs); results, warnings and errors still print.",
)
def main(quiet: bool) -> None:
    """Predict human pass and churn rates of game levels from AI gameplay, with uncertainty.

    Data flows one way: game -> runs -> features -> predictors -> reports.
    """
