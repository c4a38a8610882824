"""The levels-to-review table as files: ``levels_to_review.csv`` and its report.md section.

The table itself is computed by :func:`sbi_churn.studies.review.levels_to_review`;
:func:`write_levels_to_review` runs it with the thresholds and player count taken from the
released levels' telemetry and writes it, for ``sbi-churn forecast`` and ``sbi-churn predict``
alike; :func:`write_point_predictions` writes the point predictors' per-level predictions
that the table's flags come from.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd

from ..tables.io import write_table

__all__ = [
    "POINT_FILE",
    "REVIEW_FILE",
    "point_flags",
    "review_markdown",
    "review_summary",
    "write_levels_to_review",
    "write_point_predictions",
    "write_review",
]

#: The file name of the table in an output folder.
REVIEW_FILE = "levels_to_review.csv"
#: The point predictors' predictions, one column per predictor and rate.
POINT_FILE = "point_predictions.csv"
#: Rows of the table shown in report.md (the CSV has every new level).
SHOWN = 15


def write_levels_to_review(
    bayesian: Any,
    features: pd.DataFrame,
    released: pd.DataFrame,
    levels: list[int],
    out_dir: Path,
    *,
    interval: float = 0.9,
    churn_threshold: float | None = None,
    pass_threshold: float | None = None,
    point_predictions: dict[str, pd.DataFrame] | None = None,
) -> pd.DataFrame:
    """Compute the levels-to-review table of ``levels`` and write ``levels_to_review.csv``.

    ``released`` is the Human table the predictor was fitted on: it gives the default
    thresholds (:func:`~sbi_churn.studies.review.review_thresholds`) and the players who start
    level 1 (:func:`~sbi_churn.studies.review.starting_players`). Returns the table.
    """
    from ..studies.review import levels_to_review, review_thresholds, starting_players

    thresholds = review_thresholds(released, churn=churn_threshold, pass_rate=pass_threshold)
    players, nominal = starting_players(released)
    review = levels_to_review(
        bayesian,
        features,
        levels,
        thresholds=thresholds,
        players=players,
        interval=interval,
        point_predictions=point_predictions,
    )
    review.attrs["players_nominal"] = nominal
    write_review(review, out_dir)
    return review


def write_point_predictions(point_predictions: dict[str, pd.DataFrame], out_dir: Path) -> Path:
    """``point_predictions.csv``: per level, ``<name>_pass_rate`` and ``<name>_churn_rate``."""
    table = pd.concat(
        {
            name: prediction[["pass_rate", "churn_rate"]]
            for name, prediction in point_predictions.items()
        },
        axis=1,
    )
    table.columns = [f"{name}_{rate}" for name, rate in table.columns]
    path = Path(out_dir) / POINT_FILE
    write_table(table.rename_axis("level").reset_index(), path)
    return path


def write_review(review: pd.DataFrame, out_dir: Path) -> Path:
    """Write the ranked table to ``out_dir/levels_to_review.csv`` (one row per new level)."""
    path = Path(out_dir) / REVIEW_FILE
    write_table(review.reset_index(), path)
    return path


def review_summary(review: pd.DataFrame) -> str:
    """One sentence: how many new levels are flagged, against which thresholds."""
    thresholds = review.attrs["thresholds"]
    flagged = int(review["flagged"].sum()) if len(review) else 0
    return (
        f"{flagged} of {len(review)} new level(s) flagged for review: {_likely(review)} to "
        f"have churn above {thresholds.churn:.2%} or a pass rate below "
        f"{thresholds.pass_rate:.2f} ({thresholds.source}). {_counted(review)}"
    )


def _counted(review: pd.DataFrame) -> str:
    """Where the player counts start, in words."""
    players = review.attrs["players"]
    if review.attrs.get("players_nominal"):
        return f"Players are counted per {players:,} starting level 1 (no player counts given)."
    return f"Players are counted from the {players:,} who start level 1."


def _likely(review: pd.DataFrame) -> str:
    """How likely a flagged level is to be past a threshold, in words."""
    probability = review.attrs.get("flag_probability", 0.5)
    return "more likely than not" if probability == 0.5 else f"over {probability:.0%} likely"


def review_markdown(review: pd.DataFrame) -> list[str]:
    """report.md lines: the summary and the top of the table, as Markdown."""
    interval = review.attrs["interval"]
    lines = ["## Levels to review", "", review_summary(review), ""]
    if review.empty:
        return lines
    points = review.attrs["point_predictors"]
    head = (
        "| rank | level | P(churn high) | P(pass low) | players lost "
        f"({interval:.0%}) | change at the end ({interval:.0%}) |"
        + "".join(f" {name} |" for name in points)
    )
    lines += [head, "|" + "---|" * (6 + len(points))]
    for level, row in review.head(SHOWN).iterrows():
        cells = [
            str(row["rank"]),
            f"**{level}**" if row["flagged"] else str(level),
            f"{row['p_churn_high']:.0%}",
            f"{row['p_pass_low']:.0%}",
            _band(row, "players_lost"),
            _band(row, "last_level_change"),
            *(point_flags(row, name) for name in points),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    if len(review) > SHOWN:
        lines += ["", f"{len(review) - SHOWN} more in [`{REVIEW_FILE}`]({REVIEW_FILE})."]
    return lines


def _band(row: pd.Series, name: str) -> str:
    if row[name] != row[name]:  # NaN: not computable (a one-level sequence)
        return "—"
    return f"{row[name]:,.0f} [{row[f'{name}_lo']:,.0f}, {row[f'{name}_hi']:,.0f}]"


def point_flags(row: pd.Series, name: str) -> str:
    """A point predictor's flags on one row of the table: ``"churn, pass"``, ... or ``"—"``."""
    flags = (("churn", row[f"{name}_churn_high"]), ("pass", row[f"{name}_pass_low"]))
    return ", ".join(word for word, on in flags if on) or "—"
