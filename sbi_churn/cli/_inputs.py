"""What a command reads: the Features table, a stored fit, the interval asked for.

``fit`` and ``predict`` both take ``--features PATH`` or ``--runs PATH`` (with the agent and
the feature set), as ``forecast`` computes its features from Runs on the fly
(:func:`features_from`); ``predict`` and ``whatif`` share ``--posterior DIR`` and
``--interval P``.
"""

from __future__ import annotations

from collections.abc import Sequence

import click

from ._options import PROBABILITY

__all__ = ["features_from", "interval_option", "posterior_option"]


def posterior_option():
    """``--posterior DIR``: a stored fit (the output folder of ``fit`` or ``forecast``)."""
    return click.option(
        "--posterior",
        "posterior_dir",
        type=click.Path(file_okay=False),
        required=True,
        help="Output folder of `sbi-churn fit` or `forecast` (holds model.json and posterior.nc).",
    )


def interval_option(help: str = "Probability of the predictive intervals."):
    """``--interval P``: the central interval's probability, default 0.9."""
    return click.option(
        "--interval",
        type=PROBABILITY,
        default=0.9,
        show_default=True,
        help=help,
    )


def features_from(
    features_path: str | None,
    runs_paths: Sequence[str],
    agent: str | None,
    feature_set: str | None,
    *,
    set_option: str = "--feature-set",
):
    """``(features table, where it came from in words)``, from exactly one of the two sources.

    Several Runs tables are concatenated (an MCTS agent's F3P takes its best-run features from
    the PPO runs). ``set_option`` is the command's name for the feature-set option, for errors.
    """
    from ..tables.errors import SbiChurnError

    if (features_path is None) == (not runs_paths):
        raise SbiChurnError("give exactly one of --features and --runs")
    if features_path is not None:
        from ..tables.io import read_features

        return read_features(features_path), f"`{features_path}`"
    if agent is None or feature_set is None:
        raise SbiChurnError(
            f"--runs needs --agent and {set_option} (with predict: those the model was fitted with)"
        )
    import pandas as pd

    from ..features import compute_features
    from ..tables.io import read_runs

    runs = pd.concat([read_runs(path) for path in runs_paths], ignore_index=True)
    table = compute_features(runs, agent, feature_set, n_levels=int(runs["level"].max()))
    listed = ", ".join(f"`{path}`" for path in runs_paths)
    return table, f"{feature_set} of {agent} from {listed}"
