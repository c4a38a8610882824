"""CMA-ES fits of the extended predictor's population parameters, its seeds side by side.

Each seed ``s`` fits ``theta`` by CMA-ES (the ``cma`` package, seeded ``s + 1``) on a cohort
of its own (:class:`~sbi_churn.population.paper_simulation.PopulationSimulator` seeded ``s``,
whose dice are common to all the candidates it simulates), minimising the loss
:class:`PopulationLoss`. The seeds' strategies advance in lockstep: each round, every running
strategy asks for a generation, and the union of the candidates is simulated in one batch per
seed and cohort, shared out over ``n_jobs`` processes (this one and a
:class:`~sbi_churn.parallel.WorkerGroup` of ``n_jobs - 1`` workers, each keeping its cohorts).
Every candidate's loss is the same in whichever batch or process it is simulated, and each
strategy draws its samples from a random state of its own, so the fits equal those of the
seeds one after another, whatever ``n_jobs``.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import warnings
from dataclasses import dataclass

import numpy as np

from ..parallel import WorkerGroup
from ..population.paper_simulation import PopulationParams, PopulationSimulator

__all__ = ["PopulationLoss", "fit_seeds", "n_workers"]


@dataclass(frozen=True)
class PopulationLoss:
    """``L(theta)`` of the extended predictor (see :mod:`sbi_churn.predictors.extended`).

    ``L = mean_l (pass_l - pass_hat_l)^2 / var_pass + w mean_l (churn_l - churn_hat_l)^2 /
    var_churn`` over the ``observed`` positions of the sequence of normalised ``difficulty``,
    with a cohort of ``n_players``; a level nobody reaches counts as pass 0, churn 1.
    """

    difficulty: np.ndarray  # (n_levels,) of the whole sequence
    observed: np.ndarray  # (n_observed,) positions of the levels with telemetry
    target_pass: np.ndarray  # (n_observed,)
    target_churn: np.ndarray  # (n_observed,)
    var_pass: float
    var_churn: float
    churn_weight: float
    fixed: PopulationParams  # its boredom_concentration and persistence_shape are kept
    n_players: int

    def params(self, x) -> PopulationParams:
        """Population parameters of a vector in :meth:`PopulationParams.to_vector` coordinates."""
        return PopulationParams.from_vector(
            np.asarray(x), self.fixed.boredom_concentration, self.fixed.persistence_shape
        )

    def __call__(self, simulator: PopulationSimulator, candidates) -> list[float]:
        """``L`` of each candidate vector, all simulated on ``simulator``'s cohort at once."""
        out = []
        for result in simulator.run_many(self.difficulty, [self.params(x) for x in candidates]):
            pass_hat = np.nan_to_num(result.pass_rate[self.observed], nan=0.0)
            churn_hat = np.nan_to_num(result.churn_rate[self.observed], nan=1.0)
            pass_term = np.mean((pass_hat - self.target_pass) ** 2) / self.var_pass
            churn_term = np.mean((churn_hat - self.target_churn) ** 2) / self.var_churn
            out.append(float(pass_term + self.churn_weight * churn_term))
        return out


class _Evaluator:
    """Losses of ``(seed, candidate)`` pairs, one cohort per seed (kept: its dice are cached)."""

    def __init__(self, loss: PopulationLoss) -> None:
        self.loss = loss
        self.simulators: dict[int, PopulationSimulator] = {}

    def __call__(self, jobs: list[tuple[int, np.ndarray]]) -> list[float]:
        out = [0.0] * len(jobs)
        for seed in dict.fromkeys(seed for seed, _ in jobs):
            where = [i for i, (s, _) in enumerate(jobs) if s == seed]
            if seed not in self.simulators:
                n_levels = len(self.loss.difficulty)
                self.simulators[seed] = PopulationSimulator(n_levels, self.loss.n_players, seed)
            losses = self.loss(self.simulators[seed], [jobs[i][1] for i in where])
            for i, value in zip(where, losses, strict=True):
                out[i] = value
        return out


class _Strategy:
    """One seed's CMA-ES, drawing from numpy's global generator swapped in for it alone.

    ``cma`` seeds and samples numpy's global generator; each strategy keeps its state apart
    so that interleaved strategies draw what each would draw alone (and the caller's
    generator is left as it was).
    """

    def __init__(self, seed: int, x0, sigma0: float, options: dict) -> None:
        import cma  # a core dependency, imported here to keep `import sbi_churn` light

        self.seed = seed
        self._state = None
        with self.own_random():
            self.es = cma.CMAEvolutionStrategy(x0, sigma0, {**options, "seed": seed + 1})

    def stop(self) -> bool:
        """Whether the strategy has met a termination criterion (e.g. ``maxfevals``)."""
        with self.own_random():
            return bool(self.es.stop())

    @contextlib.contextmanager
    def own_random(self):
        # The legacy global generator is what cma samples from (hence noqa).
        caller = np.random.get_state()  # noqa: NPY002
        if self._state is not None:
            np.random.set_state(self._state)  # noqa: NPY002
        try:
            yield
        finally:
            self._state = np.random.get_state()  # noqa: NPY002
            np.random.set_state(caller)  # noqa: NPY002


def fit_seeds(
    loss: PopulationLoss,
    seeds: list[int],
    x0: np.ndarray,
    sigma0: float,
    max_evaluations: int,
    bounds: tuple[np.ndarray, np.ndarray],
    n_jobs: int,
) -> list[tuple[np.ndarray, float, int]]:
    """CMA-ES per seed within ``bounds``: ``(x_best, loss, evaluations)`` for each seed.

    ``n_jobs`` processes simulate each round's candidates (see the module docstring).
    """
    options = {
        "maxfevals": max_evaluations,
        "bounds": [list(bounds[0]), list(bounds[1])],
        "verbose": -9,
    }
    local = _Evaluator(loss)
    workers = WorkerGroup(_Evaluator, [(loss,)] * (n_jobs - 1)) if n_jobs > 1 else None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # cma's notes on bounds and numpy seeding
            strategies = [_Strategy(seed, x0, sigma0, options) for seed in seeds]
            running = [s for s in strategies if not s.stop()]
            while running:
                asked = []
                for strategy in running:
                    with strategy.own_random():
                        asked.append(strategy.es.ask())
                jobs = [(s.seed, x) for s, xs in zip(running, asked, strict=True) for x in xs]
                # Contiguous shares: a seed's candidates stay together, one batch per process.
                cuts = np.linspace(0, len(jobs), n_jobs + 1).round().astype(int)
                shares = [jobs[a:b] for a, b in itertools.pairwise(cuts)]
                if workers is not None:
                    workers.start("__call__", [(share,) for share in shares[1:]])
                losses = local(shares[0])
                if workers is not None:
                    losses += [value for share in workers.results() for value in share]
                start = 0
                for strategy, xs in zip(running, asked, strict=True):
                    with strategy.own_random():
                        strategy.es.tell(xs, losses[start : start + len(xs)])
                    start += len(xs)
                running = [s for s in running if not s.stop()]
    finally:
        if workers is not None:
            workers.close()
    return [
        (np.asarray(s.es.result.xbest), float(s.es.result.fbest), int(s.es.result.evaluations))
        for s in strategies
    ]


def n_workers(n_jobs: int | None, cap: int) -> int:
    """Processes for scikit-learn's ``n_jobs`` (``None``: 1; ``-1``: one per CPU), <= ``cap``."""
    import multiprocessing

    if multiprocessing.current_process().daemon:
        return 1  # a daemonic process may not start children
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    cpus = cpus or 1
    if n_jobs is None:
        n_jobs = 1
    elif n_jobs < 0:
        n_jobs = max(cpus + 1 + n_jobs, 1)
    elif n_jobs == 0:
        raise ValueError("n_jobs must not be 0 (1: no worker processes; -1: one per CPU)")
    return max(1, min(n_jobs, cap))
