"""``sbi-churn benchmark``: build the virtual-human benchmark step by step (each resumable).

    sbi-churn benchmark curves --out DIR     human-like play on a grid of skills, per level
    sbi-churn benchmark cohort --out DIR     the cohort through the ladder -> the Human table
    sbi-churn benchmark card --out DIR       the data card, from the files themselves

Every step reads and writes the same folder (by default the bundled
``sbi_churn/data/benchmark``); the data card there gives the commands and settings used.
"""

from __future__ import annotations

import json
from pathlib import Path

import click

from ..virtual_humans import BUNDLED_DIR as DEFAULT_DIR
from ._options import FOLDER, count_option, fidelity_option, seed_option, workers_option
from ._progress import quiet

#: The default seed of the skill-curve plays and of the cohort (the committed benchmark's).
BENCHMARK_SEED = 20211018


def _out_option(help_text: str):
    """The benchmark folder every step reads and writes."""
    return click.option(
        "--out",
        "out_dir",
        type=FOLDER,
        default=str(DEFAULT_DIR),
        show_default=True,
        help=help_text,
    )


@click.group()
def benchmark() -> None:
    """Build the virtual-human benchmark (a benchmark, not human data)."""


@benchmark.command()
@_out_option("Benchmark folder; plays go to OUT/skill_plays/.")
@click.option(
    "--levels",
    "n_levels",
    type=click.IntRange(1, 168),
    default=168,
    show_default=True,
    help="Play the first N levels of the committed ladder.",
)
@count_option("--episodes", default=24, help="Episodes per (level, skill): the Monte-Carlo budget.")
@count_option(
    "--skills", "n_skills", default=9, help="Points of the skill grid on [-3, 3].", least=2
)
@fidelity_option()
@workers_option()
@seed_option(BENCHMARK_SEED)
def curves(
    out_dir: str,
    n_levels: int,
    episodes: int,
    n_skills: int,
    fidelity: str,
    workers: int,
    seed: int,
) -> None:
    """Estimate each level's pass probability as a function of skill (resumable)."""
    import numpy as np

    from ..tables.errors import require

    require("pymunk", "game", "Playing the game")
    from sbi_churn.env import ladder

    from ..agents.skill_curves import CurveSettings, curves_from_plays, estimate_skill_curves

    settings = CurveSettings(
        skills=tuple(np.round(np.linspace(-3.0, 3.0, n_skills), 6).tolist()),
        episodes=episodes,
        fidelity=fidelity,
        seed=seed,
    )
    out = Path(out_dir)
    _check_resume_settings(out / "skill_curves_settings.json", settings.to_dict())
    plays = estimate_skill_curves(
        ladder()[:n_levels], out / "skill_plays", settings, workers=workers, progress=not quiet()
    )
    skill_curves = curves_from_plays(plays)
    _write_curves(skill_curves, out / "skill_curves.csv")
    click.echo(
        f"{out / 'skill_curves.csv'}: {skill_curves.n_levels} levels x "
        f"{skill_curves.skill_grid.size} skills from {len(plays)} episodes."
    )


@benchmark.command()
@_out_option("Benchmark folder holding skill_curves.csv.")
@count_option("--players", default=None, help="Cohort size (default: the config's, 95 266).")
@seed_option(BENCHMARK_SEED)
def cohort(out_dir: str, players: int | None, seed: int) -> None:
    """Send the cohort through the ladder; write human.csv and cohort_attempts.csv."""
    import dataclasses

    from ..tables.io import write_table
    from ..virtual_humans.cohort import CohortConfig, simulate_cohort

    out = Path(out_dir)
    skill_curves = _read_curves(out / "skill_curves.csv")
    config = CohortConfig()
    if players is not None:
        config = dataclasses.replace(config, n_players=players)
    human, attempts = simulate_cohort(skill_curves, config, seed=seed)
    write_table(human, out / "human.csv")
    write_table(attempts, out / "cohort_attempts.csv")
    (out / "cohort_config.json").write_text(
        json.dumps({"seed": seed, **config.to_dict()}, indent=2)
    )
    click.echo(
        f"{out / 'human.csv'}: {len(human)} levels; pass rate "
        f"{human['pass_rate'].min():.3f}-{human['pass_rate'].max():.3f}, churn rate "
        f"{human['churn_rate'].min():.4f}-{human['churn_rate'].max():.4f}; "
        f"{human['players'].iat[-1]} of {config.n_players} players reach level {len(human)}."
    )


@benchmark.command()
@_out_option("Benchmark folder.")
def card(out_dir: str) -> None:
    """Write the data card (README.md) and its pass-versus-churn figure from the files."""
    from ..virtual_humans.card import write_data_card

    click.echo(f"{write_data_card(out_dir)}: data card written.")


def _check_resume_settings(path: Path, settings: dict) -> None:
    """Record the Monte-Carlo settings before playing; refuse to resume with other ones."""
    from ..tables.errors import SbiChurnError

    settings = json.loads(json.dumps(settings))  # tuples -> lists, as stored
    if path.is_file():
        stored = json.loads(path.read_text())
        if stored != settings:
            changed = sorted(k for k in settings if stored.get(k) != settings[k])
            raise SbiChurnError(
                f"{path}: the plays there were made with other settings ({', '.join(changed)} "
                "differ); resume with the stored settings or choose another --out."
            )
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(settings, indent=2))


def _write_curves(curves, path: Path) -> None:
    import pandas as pd

    from ..tables.io import write_table

    rows = [
        {
            "level": level + 1,
            "skill": float(s),
            "pass_probability": float(p),
            "moves_left_ratio": float(m),
        }
        for level in range(curves.n_levels)
        for s, p, m in zip(
            curves.skill_grid,
            curves.pass_probability[level],
            curves.moves_left_ratio[level],
            strict=True,
        )
    ]
    write_table(pd.DataFrame(rows), path)


def _read_curves(path: Path):
    import pandas as pd

    from ..tables.errors import SbiChurnError
    from ..virtual_humans.cohort import SkillCurves

    if not path.is_file():
        raise SbiChurnError(f"{path}: no skill curves yet; run `sbi-churn benchmark curves` first.")
    table = pd.read_csv(path)
    grid = sorted(table["skill"].unique())
    wide_p = table.pivot(index="level", columns="skill", values="pass_probability")[grid]
    wide_m = table.pivot(index="level", columns="skill", values="moves_left_ratio")[grid]
    return SkillCurves(pd.Index(grid).to_numpy(float), wide_p.to_numpy(), wide_m.to_numpy())
