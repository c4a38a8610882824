"""``sbi-churn --quiet``: every command's progress bars go off, nothing else changes."""

from __future__ import annotations

import click

from sbi_churn.cli import main
from sbi_churn.cli._progress import progress_bar, quiet


def _bar_in_a_command(args: list[str]) -> tuple[bool, bool]:
    """``(quiet(), the bar's disable)`` inside a command under ``sbi-churn ARGS``, the group's
    own option parsing included."""
    root = main.make_context("sbi-churn", [*args, "diagnose"])
    with root, click.Context(click.Command("probe"), parent=root):
        bar = progress_bar(total=3, disable=False)
        disabled = bar.disable  # before close(), which sets it
        bar.close()
        return quiet(), disabled


def test_quiet_turns_every_progress_bar_off():
    assert _bar_in_a_command(["--quiet"]) == (True, True)
    assert _bar_in_a_command(["-q"]) == (True, True)
    assert _bar_in_a_command([]) == (False, False)


def test_the_option_is_listed_in_the_help():
    from click.testing import CliRunner

    assert "--quiet" in CliRunner().invoke(main, ["--help"]).output


def test_outside_a_command_bars_follow_their_arguments():
    assert click.get_current_context(silent=True) is None and not quiet()
    bar = progress_bar(total=1, disable=True)
    assert bar.disable
