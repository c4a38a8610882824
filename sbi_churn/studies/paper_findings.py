"""The paper's published numbers, and its findings checked on our tables.

Roohi et al., CHI PLAY 2021: Table 1 (MSE of pass and churn rate predictions, mean and sd over
5 folds, for the 12 configurations), Table 2 (four MCTS variants and the DRL agent on the five
hardest levels) and the Spearman correlations and best-run fractions of Section 5.2 / Figure 2.

:func:`findings` checks the four findings the paper draws from them. Every configuration is
scored on the same folds, so each comparison is made on fold-paired differences
``d_k = score_k(a) - score_k(b)``, reported as ``mean(d) ± sd(d) / sqrt(K)`` over the ``K``
folds; a verdict compares fold means (``mean(d) < 0``), the standard error says how clear it is.
Configurations use the paper's agent names (DRL, MCTS).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

__all__ = [
    "FEATURE_SETS",
    "PAPER_AGENTS",
    "PAPER_FIGURE2",
    "PAPER_TABLE1",
    "PAPER_TABLE2",
    "POINT_PREDICTORS",
    "Finding",
    "findings",
]

#: Agent id in the Runs tables -> the paper's name for it.
PAPER_AGENTS: dict[str, str] = {"ppo": "DRL", "mcts-drl-myopic": "MCTS"}
FEATURE_SETS: tuple[str, ...] = ("F16", "F3", "F3P")
POINT_PREDICTORS: tuple[str, ...] = ("baseline", "extended")
_AGENTS = tuple(PAPER_AGENTS.values())

#: The paper's Table 1 (Roohi et al., CHI PLAY 2021): MSE mean and sd over 5 folds.
PAPER_TABLE1 = pd.DataFrame(
    [
        ("baseline", "DRL", "F16", 0.01890, 0.00514, 0.00014, 0.00003),
        ("baseline", "DRL", "F3", 0.02041, 0.00453, 0.00012, 0.00003),
        ("baseline", "DRL", "F3P", 0.01742, 0.00368, 0.00012, 0.00003),
        ("baseline", "MCTS", "F16", 0.02040, 0.00370, 0.00013, 0.00003),
        ("baseline", "MCTS", "F3", 0.01919, 0.00305, 0.00012, 0.00003),
        ("baseline", "MCTS", "F3P", 0.01452, 0.00207, 0.00012, 0.00003),
        ("extended", "DRL", "F16", 0.01953, 0.00482, 0.00008, 0.00002),
        ("extended", "DRL", "F3", 0.01984, 0.00548, 0.00008, 0.00002),
        ("extended", "DRL", "F3P", 0.01755, 0.00464, 0.00007, 0.00003),
        ("extended", "MCTS", "F16", 0.02048, 0.00405, 0.00008, 0.00002),
        ("extended", "MCTS", "F3", 0.01925, 0.00369, 0.00008, 0.00002),
        ("extended", "MCTS", "F3P", 0.01419, 0.00216, 0.00007, 0.00002),
    ],
    columns=[
        "predictor",
        "agent",
        "feature_set",
        "pass_mse_mean",
        "pass_mse_std",
        "churn_mse_mean",
        "churn_mse_std",
    ],
)

#: The paper's Table 2: per method, (pass rate, moves-left ratio, cleared-goal share) on its
#: five hardest levels 116, 120, 130, 140 and 146.
PAPER_TABLE2: dict[str, tuple[tuple[float, ...], ...]] = {
    "mcts-vanilla": ((0, 0, 0.15, 0, 0), (0, 0, 0.04, 0, 0), (0.24, 0, 0.67, 0.29, 0.4)),
    "mcts-drl": ((0, 0.1, 0.55, 0, 0), (0, 0.02, 0.08, 0, 0), (0.2, 0.1, 0.82, 0.29, 0.02)),
    "mcts-myopic": (
        (0.2, 0.3, 0.05, 0.05, 0.05),
        (0.02, 0.03, 0.01, 0, 0),
        (0.56, 0.78, 0.72, 0.58, 0.76),
    ),
    "mcts-drl-myopic": (
        (0.6, 0.4, 0.15, 0.2, 0.45),
        (0.06, 0.04, 0.01, 0.01, 0.05),
        (0.82, 0.7, 0.78, 0.59, 0.89),
    ),
    "ppo": ((0, 0.002, 0.006, 0, 0), (0, 0.0015, 0.0046, 0, 0), (0.13, 0.43, 0.33, 0.31, 0.08)),
}
#: The paper's Spearman rho of the F3 features (all DRL runs) with human pass rate (Section 5.2)
#: and the best-run percentage it chose for each from its Figure 2.
PAPER_FIGURE2 = {
    "pass_mean": (0.80, 100.0),
    "moves_left_ratio_mean": (0.74, 15.0),
    "goals_cleared_pct_mean": (0.60, 5.0),
}


@dataclass(frozen=True)
class Finding:
    """One of the paper's claims checked on our tables.

    ``verdict``: ``"holds"``, ``"partly"``, ``"does not hold"`` or ``"not computed"``.
    """

    claim: str
    verdict: str
    evidence: str


def _label(predictor: str, agent: str, fs: str) -> str:
    return f"{predictor.capitalize()}-{agent}-{fs}"


def _paired(folds: pd.DataFrame, a: tuple, b: tuple, score: str) -> tuple[float, float]:
    """Mean and standard error over folds of ``score(a) - score(b)``; configurations as
    ``(predictor, agent, feature_set)``."""
    scores = folds.set_index(["predictor", "agent", "feature_set", "fold"])[score].sort_index()
    d = (scores.loc[a] - scores.loc[b]).to_numpy()
    se = float(np.std(d, ddof=1) / np.sqrt(len(d))) if len(d) > 1 else float("nan")
    return float(np.mean(d)), se


def _verdict(wins: int, total: int) -> str:
    if total == 0:
        return "not computed"
    return "holds" if wins == total else "does not hold" if wins == 0 else "partly"


def _ran(folds: pd.DataFrame) -> set[tuple[str, str, str]]:
    return set(zip(folds["predictor"], folds["agent"], folds["feature_set"], strict=True))


def _count(claim: str, results: list[tuple[bool, str]], what: str) -> Finding:
    wins = sum(won for won, _ in results)
    if not results:
        return Finding(claim, "not computed", "the configurations were not run")
    text = "; ".join(line for _, line in results)
    return Finding(claim, _verdict(wins, len(results)), f"{wins} of {len(results)} {what}: {text}")


def _f3p_finding(folds: pd.DataFrame) -> Finding:
    ran, results = _ran(folds), []
    for predictor in POINT_PREDICTORS:
        for agent in _AGENTS:
            if not all((predictor, agent, fs) in ran for fs in FEATURE_SETS):
                continue
            f3p = (predictor, agent, "F3P")
            (d16, se16), (d3, se3) = (
                _paired(folds, f3p, (predictor, agent, fs), "pass_mse") for fs in ("F16", "F3")
            )
            won = d16 < 0 and d3 < 0
            results.append(
                (
                    won,
                    f"{predictor.capitalize()}-{agent} {'yes' if won else 'no'} "
                    f"(F3P − F16 {d16:+.5f} ± {se16:.5f}, F3P − F3 {d3:+.5f} ± {se3:.5f})",
                )
            )
    claim = "F3P predicts pass rates better than F16 and F3 (every predictor and agent)"
    return _count(claim, results, "(predictor, agent) pairs")


def _churn_finding(folds: pd.DataFrame) -> Finding:
    ran, results = _ran(folds), []
    for agent in _AGENTS:
        for fs in FEATURE_SETS:
            pair = (("extended", agent, fs), ("baseline", agent, fs))
            if not (pair[0] in ran and pair[1] in ran):
                continue
            d, se = _paired(folds, *pair, "churn_mse")
            results.append((d < 0, f"{agent}-{fs} {d:+.6f} ± {se:.6f}"))
    claim = "The extended predictor predicts churn better than the baseline"
    return _count(claim, results, "(agent, features), extended − baseline churn MSE")


def _best_finding(folds: pd.DataFrame) -> Finding:
    claim = "Extended-MCTS-F3P is the best of the 12 configurations"
    target = ("extended", "MCTS", "F3P")
    mean = folds.groupby(["predictor", "agent", "feature_set"])[["pass_mse", "churn_mse"]].mean()
    paper = mean[mean.index.get_level_values(0).isin(POINT_PREDICTORS)]
    if target not in paper.index or len(paper) < 2:
        return Finding(claim, "not computed", "the configurations were not run")
    ranked = paper["pass_mse"].sort_values()
    order = list(ranked.index)
    rank = order.index(target) + 1
    churn_rank = list(paper["churn_mse"].sort_values().index).index(target) + 1
    rival = order[1] if order[0] == target else order[0]
    d, se = _paired(folds, target, rival, "pass_mse")
    evidence = (
        f"it ranks {rank} of {len(order)} by pass-rate MSE ({ranked[target]:.5f}; lowest "
        f"{_label(*order[0])} {ranked.iloc[0]:.5f}) and {churn_rank} of {len(order)} by "
        f"churn-rate MSE; minus {_label(*rival)}: {d:+.5f} ± {se:.5f}"
    )
    bayes = mean.loc[mean.index.get_level_values(0) == "bayesian", "pass_mse"]
    if len(bayes):
        evidence += (
            f". The Bayesian model (not in the paper) at best: {_label(*bayes.idxmin())} "
            f"{bayes.min():.5f}"
        )
    return Finding(claim, _verdict(rank == 1, 1), evidence)


def _table2_finding(table2: pd.DataFrame | None) -> Finding:
    claim = "DRL-Myopic MCTS plays the hardest levels best (Table 2)"
    if table2 is None:
        return Finding(claim, "not computed", "no hardest-levels runs in the benchmark folder")
    metrics = ["pass_rate", "moves_left_ratio", "goals_cleared_pct"]
    means = table2.groupby("agent")[metrics].mean().sort_values(metrics, ascending=False)
    leaders = list(means.index[means["pass_rate"] == means["pass_rate"].max()])
    holds = "mcts-drl-myopic" in leaders
    evidence = "mean over the levels of pass rate / moves-left ratio / cleared goals: "
    evidence += "; ".join(
        f"{agent} {r.pass_rate:.2f} / {r.moves_left_ratio:.3f} / {r.goals_cleared_pct:.2f}"
        for agent, r in means.iterrows()
    )
    others = [a for a in leaders if a != "mcts-drl-myopic"]
    if holds and others:
        evidence += f" (tied on pass rate with {', '.join(others)})"
    return Finding(claim, _verdict(holds, 1), evidence)


def findings(folds: pd.DataFrame, table2: pd.DataFrame | None = None) -> list[Finding]:
    """The paper's four findings, checked on per-fold scores and the Table 2 summary.

    1. F3P gives a lower pass-rate MSE than F16 and F3, for each (predictor, agent) of the 12;
    2. the extended predictor gives a lower churn-rate MSE than the baseline, for each
       (agent, feature set);
    3. Extended-MCTS-F3P has the lowest pass-rate MSE of the 12 configurations;
    4. DRL-Myopic MCTS has the highest mean AI pass rate over the hardest levels (ties on pass
       rate count for it), from :func:`sbi_churn.studies.table2.summarise`'s table.

    ``folds`` has ``predictor``, ``agent`` (the paper's names), ``feature_set``, ``fold``,
    ``pass_mse`` and ``churn_mse``. A finding whose configurations or table are absent is
    ``"not computed"``.
    """
    return [
        _f3p_finding(folds),
        _churn_finding(folds),
        _best_finding(folds),
        _table2_finding(table2),
    ]
