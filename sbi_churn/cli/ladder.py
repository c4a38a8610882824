"""``sbi-churn ladder``: generate the level ladder, render a contact sheet of levels."""

from __future__ import annotations

from pathlib import Path

import click

from ..tables.errors import SbiChurnError, require


def _env():
    require("pymunk", "game", "The level ladder")
    require("gymnasium", "game", "The level ladder")
    import sbi_churn.env as env

    return env


def _parse_levels(text: str | None, n_max: int) -> list[int]:
    """``"1-12,24,36"`` -> [1, ..., 12, 24, 36]; None -> all levels."""
    if not text:
        return list(range(1, n_max + 1))
    out: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.strip().partition("-")
        try:
            a, b = int(lo), int(hi or lo)
        except ValueError:
            raise SbiChurnError(f"--levels: {part!r} is not a level or a range like 1-12") from None
        if not 1 <= a <= b <= n_max:
            raise SbiChurnError(f"--levels: {part!r} is outside the ladder's levels 1..{n_max}")
        out.extend(range(a, b + 1))
    return out


@click.group()
def ladder() -> None:
    """Generate the level ladder or render a contact sheet of its levels."""


@ladder.command()
@click.option("--seed", type=int, default=None, help="Generator seed (default: the committed one).")
@click.option("-n", "n_levels", type=click.IntRange(1, 168), default=168, show_default=True)
@click.option(
    "--out",
    type=click.Path(file_okay=False),
    default=None,
    help="Folder for level_NNN.json (default: the package's env/levels).",
)
def generate(seed: int | None, n_levels: int, out: str | None) -> None:
    """Generate levels 1..N deterministically and write them as JSON files."""
    from ._progress import progress_bar

    env = _env()
    seed = env.LADDER_SEED if seed is None else seed
    folder = Path(out) if out else Path(env.__file__).parent / "levels"
    with progress_bar(total=n_levels, desc="calibrating levels", unit="level") as bar:
        levels = env.generate_ladder(seed, n_levels, progress=lambda _: bar.update())
    paths = env.write_ladder(levels, folder)
    click.echo(f"wrote {len(paths)} levels (seed {seed}) to {folder}")


@ladder.command()
@click.argument("png", type=click.Path(dir_okay=False))
@click.option("--levels", "levels_text", default=None, help="Levels, e.g. '1-24,48'; default all.")
@click.option(
    "--folder",
    type=click.Path(file_okay=False, exists=True),
    default=None,
    help="Read level_NNN.json from here instead of the committed ladder.",
)
@click.option("--columns", type=click.IntRange(1, 40), default=12, show_default=True)
@click.option(
    "--tile",
    type=click.IntRange(48, 512),
    default=160,
    show_default=True,
    help="Tile size in pixels.",
)
def sheet(png: str, levels_text: str | None, folder: str | None, columns: int, tile: int) -> None:
    """Render the levels' starting boards as one contact-sheet PNG."""
    env = _env()
    from sbi_churn.env.sheet import contact_sheet

    if folder:
        files = sorted(Path(folder).glob("level_*.json"))
        if not files:
            raise SbiChurnError(f"{folder}: holds no level_*.json files")
        all_levels = [env.load_level(f) for f in files]
    else:
        all_levels = env.ladder()
    chosen = _parse_levels(levels_text, len(all_levels))
    image = contact_sheet([all_levels[i - 1] for i in chosen], chosen, columns=columns, tile=tile)
    from PIL import Image

    Image.fromarray(image).save(png)
    click.echo(f"wrote {png}: {len(chosen)} levels, {image.shape[1]} x {image.shape[0]} px")
