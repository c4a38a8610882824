"""``sbi-churn whatif``: move, remove, insert or change levels on a stored fit; see downstream.

The edits become the Bayesian predictor's ``what_if`` edits (its Python API), so the command's
numbers are the Python call's. Levels are named by their number in the base sequence;
``--move LEVEL:POSITION`` puts a level at a position of the sequence left after the removals
(the other levels keep their order around it); ``--insert AFTER:FROM`` and ``--set-features
LEVEL:FROM`` take their features from level FROM of the base sequence or from a one-row
Features table (a path). Edits apply in the order: feature changes, removals, moves, inserts.
"""

from __future__ import annotations

from pathlib import Path

import click

from ._inputs import interval_option, posterior_option
from ._options import features_option, out_option

#: Rows printed (the CSV holds the whole sequence).
SHOWN = 25


@click.command()
@posterior_option()
@features_option("Features table of the base sequence. Default: the one the model was fitted on.")
@click.option(
    "--move",
    "moves",
    multiple=True,
    metavar="LEVEL:POSITION",
    help="Put LEVEL at POSITION (1-based, in the sequence after removals). Repeatable.",
)
@click.option(
    "--remove", "removes", multiple=True, type=int, metavar="LEVEL", help="Drop LEVEL. Repeatable."
)
@click.option(
    "--insert",
    "inserts",
    multiple=True,
    metavar="AFTER:FROM",
    help="Insert a new level after level AFTER (0: first) with the features of level FROM or "
    "of the one-row Features table at path FROM. Repeatable.",
)
@click.option(
    "--set-features",
    "changes",
    multiple=True,
    metavar="LEVEL:FROM",
    help="Give LEVEL the features of level FROM (or of the one-row table at path FROM).",
)
@interval_option("Probability of the intervals.")
@out_option("Output folder: whatif.csv and whatif.png.", default="whatif-output")
def whatif(posterior_dir, features_path, moves, removes, inserts, changes, interval, out) -> None:
    """Edit the level sequence of a stored fit and print the predicted change downstream.

    Prints, for every level from the first one the edits touch, its churn with interval, the
    change of its churn against the same level in the base sequence (paired posterior draws)
    and the retention after it; then the change in the share (and number) of players still
    playing after the last level. Writes whatif.csv and the figure whatif.png to OUT.
    """
    import pandas as pd

    from ..inference.model_store import load_model
    from ..plots.whatif import plot_what_if
    from ..studies.review import starting_players
    from ..tables.io import read_features, read_human, write_table

    folder = Path(posterior_dir)
    predictor = load_model(folder)
    features = read_features(features_path or folder / "features.csv")
    edits = sequence_edits(features, moves, removes, inserts, changes)
    table = predictor.what_if(features, edits, interval=interval)
    base = predictor.retention_curve(features, interval=interval)["retention_latent"]
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_table(table.reset_index(), out_dir / "whatif.csv")
    plot_what_if(table, base, out_dir / "whatif.png", interval=interval)

    changed = table["edited"] | (table["source_level"] != table.index.to_series())
    first = int(table.index[changed.to_numpy()].min()) if changed.any() else 1
    shown = table.loc[first:]
    click.echo(f"What if ({len(edits)} edit(s)); levels from {first} on, {interval:.0%} intervals:")
    rows = pd.DataFrame(
        {
            "from": ["new" if s == 0 else str(s) for s in shown["source_level"]],
            "churn": _bands(shown, "churn_rate", "{:.2%}"),
            "churn change": _bands(shown, "churn_change", "{:+.2%}"),
            "retention": _bands(shown, "retention", "{:.3f}"),
        },
        index=shown.index,
    )
    click.echo(rows.head(SHOWN).to_string())
    if len(rows) > SHOWN:
        click.echo(f"... {len(rows) - SHOWN} more levels in {out_dir / 'whatif.csv'}")
    mean, lo, hi = table.attrs["final_retention_change"]
    players, nominal = starting_players(read_human(folder / "human.csv"))
    per = f"per {players:,} starting players" if nominal else f"of {players:,} starting level 1"
    click.echo(
        f"Still playing after the last level: change {mean:+.4f} [{lo:+.4f}, {hi:+.4f}] of "
        f"the starting players, {players * mean:+,.0f} [{players * lo:+,.0f}, "
        f"{players * hi:+,.0f}] players ({per})."
    )
    click.echo(f"Wrote {out_dir / 'whatif.csv'} and {out_dir / 'whatif.png'}.")


def _bands(table, name: str, fmt: str) -> list[str]:
    """``mean [lo, hi]`` strings of a column with ``_lo``/``_hi``; ``—`` where NaN."""
    return [
        "—" if m != m else f"{fmt.format(m)} [{fmt.format(lo)}, {fmt.format(hi)}]"
        for m, lo, hi in zip(table[name], table[f"{name}_lo"], table[f"{name}_hi"], strict=True)
    ]


def sequence_edits(features, moves, removes, inserts, changes) -> list[dict]:
    """The command line's edits as the predictor's ``what_if`` edits, checked.

    Raises :class:`~sbi_churn.tables.errors.SbiChurnError` in one line for a level that is not
    in the sequence, a level named twice, two levels moved to one position, a position past
    the end, or no edit at all.
    """
    from ..tables.errors import SbiChurnError

    levels = [int(v) for v in features["level"]]
    names = [c for c in features.columns if c != "level"]
    span = f"the sequence has levels {levels[0]}-{levels[-1]}"

    def level(value, option: str, *, zero: bool = False) -> int:
        try:
            number = int(value)
        except ValueError:
            raise SbiChurnError(f"{option} {value}: {value!r} is not a level number") from None
        if number not in levels and not (zero and number == 0):
            raise SbiChurnError(f"{option} {value}: there is no level {number} ({span})")
        return number

    def pair(text: str, option: str) -> tuple[str, str]:
        head, sep, tail = text.partition(":")
        if not sep or not head or not tail:
            raise SbiChurnError(f"{option} {text}: expected two values separated by ':'")
        return head, tail

    def source(value: str, option: str) -> dict[str, float]:
        if value.isdigit():
            row = features.loc[features["level"] == level(value, option)].iloc[0]
            return {name: float(row[name]) for name in names}
        from ..tables.io import read_features

        table = read_features(value)
        if len(table) != 1:
            raise SbiChurnError(f"{option}: {value} has {len(table)} rows; give a one-row table")
        return {name: float(table[name].iloc[0]) for name in names if name in table}

    if not (moves or removes or inserts or changes):
        raise SbiChurnError("no edit given; use --move, --remove, --insert or --set-features")
    edits: list[dict] = []
    named: dict[int, str] = {}

    def claim(number: int, option: str) -> None:
        if number in named:
            raise SbiChurnError(f"{option}: level {number} is already edited by {named[number]}")
        named[number] = option

    for text in changes:
        target, origin = pair(text, "--set-features")
        number = level(target, "--set-features")
        claim(number, f"--set-features {text}")
        edits.append({"set_features": source(origin, "--set-features"), "level": number})
    for value in removes:
        claim(level(value, "--remove"), f"--remove {value}")
        edits.append({"remove": int(value)})
    present = [v for v in levels if v not in removes]
    if moves:
        placed: dict[int, int] = {}
        for text in moves:
            target, where = pair(text, "--move")
            number = level(target, "--move")
            claim(number, f"--move {text}")
            try:
                position = int(where)
            except ValueError:
                raise SbiChurnError(f"--move {text}: {where!r} is not a position") from None
            if not 1 <= position <= len(present):
                raise SbiChurnError(
                    f"--move {text}: position {position} is outside 1-{len(present)} "
                    "(the sequence after removals)"
                )
            if position in placed:
                raise SbiChurnError(
                    f"--move {text}: position {position} is already taken by level "
                    f"{placed[position]}; give each moved level its own position"
                )
            placed[position] = number
        rest = iter(v for v in present if v not in placed.values())
        order = [placed.get(p) or next(rest) for p in range(1, len(present) + 1)]
        edits.append({"reorder": order})
    # Each insert goes right after its level, so inserts after the same level go in reverse
    # to keep the command line's order.
    for text in reversed(inserts):
        after, origin = pair(text, "--insert")
        number = level(after, "--insert", zero=True)
        if number in removes:
            raise SbiChurnError(f"--insert {text}: level {number} is removed by --remove")
        features_of = source(origin, "--insert")
        missing = [name for name in names if name not in features_of]
        if missing:
            raise SbiChurnError(f"--insert {text}: {origin} has no feature {missing[0]!r}")
        edits.append({"insert": features_of, "after": number})
    return edits


__all__ = ["sequence_edits", "whatif"]
