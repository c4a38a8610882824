"""The figures of ``bench_worlds.py``: coverage, MSE and targets of a world, and its tables.

A world's result (``bench_worlds.run_world``) holds every held-out level's truth and the
predictions with their intervals; :func:`coverage_of`, :func:`mse_of` and :func:`targets` score
it, :func:`world_line` and :func:`summary_lines` write it and the pooled figures as text.
"""

from __future__ import annotations

import argparse
import math
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

#: The code whose change changes a result: it goes into every result file's key.
CODE = (
    "sbi_churn/population/*.py",
    "sbi_churn/predictors/*.py",
    "sbi_churn/worlds/*.py",
    "sbi_churn/features/*.py",
    "sbi_churn/studies/forecast.py",
)
AGENT, FEATURE_SET = "mcts-drl-myopic", "F3P"  # the CLI forecast's defaults
INTERVALS = (0.9, 0.5)
#: Targets per world (see ``bench_worlds``' docstring).
TARGETS = {
    "r_hat": 1.01,
    "ess": 400.0,
    "coverage": {0.9: (0.85, 0.95), 0.5: (0.40, 0.60)},
}
RATES = {"pass": "pass_rate", "churn": "churn_rate"}
ROOT = Path(__file__).resolve().parents[1]


def git(*command: str) -> str:
    try:
        done = subprocess.run(
            ["git", *command], cwd=ROOT, capture_output=True, text=True, check=True, timeout=30
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return done.stdout.strip()


def coverage(inside: list[bool]) -> dict[str, Any]:
    n = len(inside)
    c = sum(inside) / n if n else float("nan")
    return {"coverage": c, "se": math.sqrt(c * (1 - c) / n) if n else float("nan"), "n": n}


def coverage_of(levels: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """``{"pass_90": {coverage, se, n}, ...}`` over the given held-out level rows."""
    out = {}
    for p in INTERVALS:
        tag = f"{round(p * 100)}"
        for short in RATES:
            inside = [
                r[f"{short}_lo{tag}"] <= r[f"{short}_human"] <= r[f"{short}_hi{tag}"]
                for r in levels
            ]
            out[f"{short}_{tag}"] = coverage(inside)
    return out


def mse_of(levels: list[dict[str, Any]], predictor: str, short: str) -> float:
    errors = [
        (r[f"{short}_{predictor}"] - r[f"{short}_human"]) ** 2
        for r in levels
        if r.get(f"{short}_{predictor}") is not None
    ]
    return sum(errors) / len(errors) if errors else float("nan")


# ---- targets and tables -----------------------------------------------------------------------


def _within(value: Any, lo: float, hi: float) -> bool:
    return value is not None and lo <= value <= hi


def targets(result: dict[str, Any]) -> dict[str, bool | None]:
    """Whether each target holds (None: not measured, e.g. no extended predictor)."""
    d = result["diagnostics"]
    sampler = (
        d["max_rhat"] is not None
        and d["max_rhat"] <= TARGETS["r_hat"]
        and d["min_bulk_ess"] is not None
        and d["min_bulk_ess"] >= TARGETS["ess"]
        and d["min_tail_ess"] is not None
        and d["min_tail_ess"] >= TARGETS["ess"]
        and d["divergences"] == 0
        and not d["stuck_chains"]
    )
    out: dict[str, bool | None] = {"sampler": sampler}
    for p, (lo, hi) in TARGETS["coverage"].items():
        tag = f"{round(p * 100)}"
        out[f"coverage_{tag}"] = all(
            _within(result["coverage"][f"{s}_{tag}"]["coverage"], lo, hi) for s in RATES
        )
    scores = result["scores"]
    bayes = scores["bayesian"]
    out["churn_vs_extended"] = (
        bayes["churn_mse"] <= scores["extended"]["churn_mse"] if "extended" in scores else None
    )
    out["pass_vs_baseline"] = (
        bayes["pass_mse"] <= scores["baseline"]["pass_mse"] if "baseline" in scores else None
    )
    return out


def _f(value: Any, spec: str) -> str:
    return (
        "-"
        if value is None or (isinstance(value, float) and math.isnan(value))
        else (format(value, spec))
    )


def _cov(c: dict[str, Any]) -> str:
    return f"{_f(c['coverage'], '.0%')}±{_f(c['se'] * 100 if c['se'] is not None else None, '.0f')}"


def _mark(ok: bool | None) -> str:
    return "n/a" if ok is None else ("ok" if ok else "FAIL")


def world_line(r: dict[str, Any]) -> str:
    """One line of a world's figures, printed as it finishes."""
    d, c, s = r["diagnostics"], r["coverage"], r["scores"]
    t = targets(r)
    mse = "; ".join(
        f"{short} MSE " + " / ".join(f"{n} {_f(s[n][f'{short}_mse'], '.2e')}" for n in s)
        for short in RATES
    )
    return (
        f"{r['world']}: held out {r['held_levels'][0]}-{r['held_levels'][1]} ({r['held_out']}); "
        f"R-hat {_f(d['max_rhat'], '.3f')}, ESS bulk {_f(d['min_bulk_ess'], '.0f')} "
        f"tail {_f(d['min_tail_ess'], '.0f')}, {d['divergences']} div, stuck "
        f"{d['stuck_chains'] or 'none'}, fit {d['fit_wall_s']:.0f} s "
        f"({_f(d['min_bulk_ess_per_s'], '.2f')} ESS/s); cover 90 % pass {_cov(c['pass_90'])} "
        f"churn {_cov(c['churn_90'])}, 50 % pass {_cov(c['pass_50'])} churn {_cov(c['churn_50'])}"
        f"; {mse}; targets: " + ", ".join(f"{k} {_mark(v)}" for k, v in t.items())
    )


def _table(head: list[str], rows: list[list[str]]) -> list[str]:
    widths = [max(len(str(x)) for x in col) for col in zip(head, *rows, strict=True)]
    fmt = "  ".join(f"{{:>{w}}}" for w in widths)
    return [fmt.format(*head), fmt.format(*("-" * w for w in widths))] + [
        fmt.format(*row) for row in rows
    ]


def summary_lines(
    results: list[dict[str, Any]], args: argparse.Namespace, code: str, pending: list[str]
) -> list[str]:
    lines = [
        f"bench_worlds, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}",
        "command: " + " ".join(shlex.quote(a) for a in [Path(sys.executable).name, *sys.argv]),
        f"git HEAD {git('rev-parse', '--short', 'HEAD')}, model code hash {code} "
        f"({', '.join(CODE)}); machine {os.cpu_count()} cores, shared with other jobs",
        f"fit: NUTS {args.chains} chains x ({args.warmup} warm-up + {args.draws} draws), seed "
        f"{args.seed}, target_accept {args.target_accept}, position trend on, F3P of {AGENT} "
        f"with PPO best-run features (bundled, misspecified); compare "
        f"{', '.join(args.compare) or 'none'}; model/misspecified worlds {args.levels} levels, "
        f"{args.players} players",
        "targets: R-hat <= 1.01, bulk and tail ESS >= 400 (every global), 0 divergences, no "
        "stuck chain; 90 % coverage 85-95 %, 50 % coverage 40-60 % (pass and churn); churn MSE "
        "<= extended's, pass MSE <= baseline's",
        "",
    ]
    if pending:
        lines += [f"NOT DONE (yet): {', '.join(pending)}", ""]
    if not results:
        return lines
    others = [n for n in ("baseline", "extended") if any(n in r["scores"] for r in results)]
    head = ["world", "levels", "fit<=", "held", "R-hat", "bulk", "tail", "div", "fit s", "ESS/s"]
    head += ["p90", "c90", "p50", "c50", "pass MSE B"] + [f"pass {n[:4]}" for n in others]
    head += ["churn MSE B"] + [f"churn {n[:4]}" for n in others]
    rows = []
    for r in results:
        d, c, s = r["diagnostics"], r["coverage"], r["scores"]
        rows.append(
            [
                r["world"],
                str(r["n_levels"]),
                str(r["last_fit_level"]),
                str(r["held_out"]),
                _f(d["max_rhat"], ".3f"),
                _f(d["min_bulk_ess"], ".0f"),
                _f(d["min_tail_ess"], ".0f"),
                str(d["divergences"]),
                f"{d['fit_wall_s']:.0f}",
                _f(d["min_bulk_ess_per_s"], ".2f"),
                _cov(c["pass_90"]),
                _cov(c["churn_90"]),
                _cov(c["pass_50"]),
                _cov(c["churn_50"]),
                _f(s["bayesian"]["pass_mse"], ".2e"),
                *[_f(s.get(n, {}).get("pass_mse"), ".2e") for n in others],
                _f(s["bayesian"]["churn_mse"], ".2e"),
                *[_f(s.get(n, {}).get("churn_mse"), ".2e") for n in others],
            ]
        )
    lines += ["Per world (coverage ± binomial SE in points; MSE on the held-out levels):", ""]
    lines += _table(head, rows)
    lines += ["", "Targets per world:", ""]
    names = list(targets(results[0]))
    lines += _table(
        ["world", *names], [[r["world"], *(_mark(v) for v in targets(r).values())] for r in results]
    )
    lines += ["", "Per world, in words:", ""] + [world_line(r) for r in results]
    for r in results:
        for warning in r["diagnostics"]["warnings"]:
            lines.append(f"  {r['world']} diagnostics: {warning[:300]}")

    pooled = [row for r in results for row in r["levels"]]
    cover = coverage_of(pooled)
    lines += ["", f"Pooled over {len(results)} worlds, {len(pooled)} held-out levels:", ""]
    for p, (lo, hi) in TARGETS["coverage"].items():
        tag = f"{round(p * 100)}"
        for short in RATES:
            cv = cover[f"{short}_{tag}"]
            lines.append(
                f"  {tag} % coverage, {short}: {cv['coverage']:.1%} ± {cv['se']:.1%} "
                f"(n {cv['n']}; target {lo:.0%}-{hi:.0%}: "
                f"{_mark(_within(cv['coverage'], lo, hi))})"
            )
    for short in RATES:
        mses = {n: mse_of(pooled, n, short) for n in ["bayesian", *others]}
        lines.append(
            f"  {short} MSE pooled over levels: "
            + ", ".join(f"{n} {_f(v, '.3e')}" for n, v in mses.items())
        )
    per_world = [
        all(v is not False for v in targets(r).values()) and targets(r)["sampler"] for r in results
    ]
    lines.append(
        f"  worlds meeting every target: {sum(per_world)} of {len(results)} (n/a targets not "
        "counted)"
    )
    return lines


# ---- main -------------------------------------------------------------------------------------
