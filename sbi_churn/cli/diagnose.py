"""``sbi-churn diagnose POSTERIOR.nc``: MCMC and LOO diagnostics of a stored posterior."""

from __future__ import annotations

from pathlib import Path

import click

from ..reports.posterior import model_parameters
from ..tables.errors import SbiChurnError
from ._options import FILE


@click.command()
@click.argument("posterior", type=click.Path(dir_okay=True))
@click.option(
    "--out",
    type=FILE,
    default=None,
    help="Write the Markdown report here instead of printing it.",
)
@click.option(
    "--var",
    "var_names",
    multiple=True,
    help="Posterior variable to check (repeatable; default: all).",
)
@click.option("--strict", is_flag=True, help="Exit with status 1 when any check fails.")
@click.option(
    "--loo/--no-loo",
    default=False,
    show_default=True,
    help="Also run PSIS-LOO with Pareto-k. Off by default: for the population model, which "
    "has a difficulty residual per level, it is invalid by design (the report says why).",
)
def diagnose(
    posterior: str, out: str | None, var_names: tuple[str, ...], strict: bool, loo: bool
) -> None:
    """Check a posterior (netCDF from `sbi-churn fit`, or its output folder).

    By default checks the population model's parameters when the posterior is one of
    `sbi-churn fit` (derived per-level rates are functions of them), else every variable.
    Reports R-hat, bulk and tail ESS, divergences, E-BFMI (and with --loo PSIS-LOO with
    Pareto-k), and explains in plain words each check that fails and what to try.
    """
    from ..inference import arviz_compat as azc
    from ..inference.diagnostics import diagnose as run_diagnose

    path = Path(posterior)
    if path.is_dir():
        path = path / "posterior.nc"
    if not path.is_file():
        raise SbiChurnError(f"{path}: no such posterior file; give a posterior.nc")
    try:
        obj = azc.load(path)
    except OSError as exc:
        raise SbiChurnError(f"{path}: could not be read as netCDF ({exc})") from exc
    try:
        report = run_diagnose(obj, list(var_names) or model_parameters(obj), loo=loo)
    except KeyError as exc:
        raise SbiChurnError(f"{path}: {exc.args[0]}") from exc
    text = report.to_markdown()
    if out is None:
        click.echo(text, nl=False)
    else:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(text)
        click.echo(f"Wrote {out}.")
    for warning in report.warnings:
        click.secho(f"Warning: {warning}", fg="yellow", err=True)
    if strict and not report.ok:
        raise SystemExit(1)
