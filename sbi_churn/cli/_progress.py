"""Progress bars of the commands, and ``sbi-churn --quiet``, which turns them all off."""

from __future__ import annotations

import click


def quiet() -> bool:
    """Whether ``sbi-churn --quiet`` was given (False outside a command)."""
    ctx = click.get_current_context(silent=True)
    return bool(ctx is not None and ctx.find_root().params.get("quiet"))


def progress_bar(*args, **kwargs):
    """``tqdm`` (``tqdm.auto``), off under ``--quiet``; else as ``kwargs`` say."""
    from tqdm.auto import tqdm

    if quiet():
        kwargs["disable"] = True
    return tqdm(*args, **kwargs)
