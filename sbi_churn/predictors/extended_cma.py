"""CMA-ES fits of the extended predictor's population parameters, its seeds side by side.

Each seed ``s`` fits ``theta`` by CMA-ES (the ``cma`` package, seeded ``s + 1``) on a cohort
of its own (:class:`~sbi_churn.population.paper_simulation.PopulationSimulator` seeded ``s``,
whose dice are common to all the candidates it simulates), minimising the loss
:class:`PopulationLoss`. The seeds' strategies advance in lockstep: each round, every running
strategy asks for a generation, and the union of the candidates is simulated in one batch per
seed and cohort, shared out over ``n_jobs`` processes (this one and ``n_jobs - 1`` workers).
Every candidate's loss is the same in whichever batch or process it is simulated, and each
strategy draws its samples from a random state of its own, so the fits equal those of the
seeds one after another, whatever ``n_jobs``.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import pickle
import subprocess
import sys
import warnings
from dataclasses import dataclass

import numpy as np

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


class _Workers:
    """``n`` worker processes, each an :class:`_Evaluator`, spoken to by pickles over pipes.

    Started as ``python -c``, not by multiprocessing: its "spawn" would re-run the caller's
    script in every worker (unless guarded by ``if __name__ == "__main__"``), and "fork" would
    copy the caller's threads (JAX, BLAS) in whatever state they were.
    """

    def __init__(self, loss: PopulationLoss, n: int) -> None:
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
        for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            env.setdefault(name, "1")  # one core per process
        command = [sys.executable, "-c", _SERVE]
        self.processes = []
        for _ in range(n):
            process = subprocess.Popen(
                command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env
            )
            self.processes.append(process)
            self._send(process, loss)

    @staticmethod
    def _send(process, message) -> None:
        pickle.dump(message, process.stdin)
        process.stdin.flush()

    def start(self, shares: list[list]) -> None:
        """Hand worker ``i`` the jobs ``shares[i]``."""
        for process, share in zip(self.processes, shares, strict=True):
            self._send(process, share)

    def results(self) -> list[list[float]]:
        """The workers' losses, in the order of the shares handed out."""
        out = []
        for process in self.processes:
            try:
                ok, value = pickle.load(process.stdout)
            except EOFError:
                raise RuntimeError(f"a worker process exited (code {process.wait()})") from None
            if not ok:
                raise value
            out.append(value)
        return out

    def close(self) -> None:
        for process in self.processes:
            with contextlib.suppress(OSError):
                self._send(process, None)
                process.stdin.close()
        for process in self.processes:
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()


_SERVE = "from sbi_churn.predictors.extended_cma import _serve; _serve()"


def _serve() -> None:
    """A worker of :class:`_Workers`: read jobs, write ``(True, losses)`` or the exception."""
    stdin, stdout = sys.stdin.buffer, sys.stdout.buffer
    sys.stdout = sys.stderr  # stray prints must not corrupt the pickles
    evaluate = _Evaluator(pickle.load(stdin))
    while (jobs := pickle.load(stdin)) is not None:
        try:
            reply = (True, evaluate(jobs))
        except Exception as error:  # handed to the caller, which raises it
            reply = (False, error)
        pickle.dump(reply, stdout)
        stdout.flush()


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
    workers = _Workers(loss, n_jobs - 1) if n_jobs > 1 else None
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
                    workers.start(shares[1:])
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
