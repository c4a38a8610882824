"""Work in other processes, in two shapes: a pool of independent tasks, a group of stateful workers.

* :func:`run_tasks` runs independent tasks ``fn(*task)`` on a
  :class:`concurrent.futures.ProcessPoolExecutor` and hands each result to ``on_done`` as it
  finishes. The playtesting runner and the skill-curve estimation use it: each task seeds itself
  from its arguments and its result is saved by ``on_done``, so what is written depends neither
  on the number of workers nor on the order the tasks finish in.
* :class:`WorkerGroup` holds ``n`` workers, each with one object built once in its own process
  (a slice of PPO's environments; a cohort simulator with its cached dice), called in lockstep:
  :meth:`~WorkerGroup.start` hands every worker its arguments, :meth:`~WorkerGroup.results`
  collects the answers in worker order. A task pool cannot do this: it gives a task to whichever
  process is free, and an environment's state lives in the process that built it.

How the processes start, and why:

* The pool uses multiprocessing's ``spawn``, never ``fork``: a fork copies the caller's threads
  (torch, JAX, BLAS) in whatever state they were, which can deadlock the child. ``spawn``
  re-imports the caller's script in each worker, so a script that starts a pool needs the
  ``if __name__ == "__main__":`` guard (the CLI has it); pools start only when asked for
  (``workers`` > 1).
* A group's workers are fresh interpreters (``python -c``) that read and write pickles on their
  standard input and output. They do not re-run the caller's script, so the extended predictor,
  which starts workers by default, works from any script, guarded or not. Each gets one BLAS /
  OpenMP thread (one core per process) unless the caller's environment sets another number.

Both stop cleanly: on an error or Ctrl-C in the caller, tasks not yet started are cancelled and
the caller waits for the running ones; a group's workers are asked to exit and killed after 10
s. A worker's exception is raised in the caller, with the worker's traceback as a note.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import pickle
import subprocess
import sys
import traceback
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

__all__ = ["WorkerGroup", "run_tasks"]

#: Thread-count variables of the BLAS / OpenMP libraries, set to 1 in a group's workers.
_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def run_tasks(
    fn: Callable[..., Any],
    tasks: Iterable[tuple],
    workers: int,
    on_done: Callable[[Any], None],
) -> None:
    """Call ``fn(*task)`` for every task; ``on_done(result)`` as each one finishes.

    ``workers`` <= 1 runs the tasks in this process, in order; otherwise a pool of up to
    ``workers`` processes runs them and ``on_done`` is called here, in the order they finish.
    ``fn`` and the tasks must be picklable (``fn`` a module-level function). On an error (of a
    task or of ``on_done``) or Ctrl-C, tasks not yet started are cancelled, the running ones
    finish, and the error is raised.
    """
    tasks = list(tasks)
    if workers <= 1:
        for task in tasks:
            on_done(fn(*task))
        return
    if not tasks:
        return
    context = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(min(workers, len(tasks)), mp_context=context)
    try:
        futures = [pool.submit(fn, *task) for task in tasks]
        for future in as_completed(futures):
            on_done(future.result())
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


class WorkerGroup:
    """Worker processes that each hold one object and are called in lockstep.

    Worker ``i`` builds ``factory(*args[i])`` once; :meth:`start` then calls one method of
    every worker's object, each with its own arguments, and :meth:`results` returns what they
    returned. ``factory``, the arguments and the results travel as pickles (``factory`` a
    module-level class or function). Close the group (or use it in a ``with`` block) to end
    the workers; workers whose caller died exit by themselves.
    """

    def __init__(self, factory: Callable[..., Any], args: Sequence[tuple]) -> None:
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
        for name in _THREAD_VARIABLES:
            env.setdefault(name, "1")
        self._processes: list[subprocess.Popen] = []
        try:
            for worker_args in args:
                process = subprocess.Popen(
                    [sys.executable, "-c", _SERVE],
                    stdin=subprocess.PIPE,
                    stdout=subprocess.PIPE,
                    env=env,
                )
                self._processes.append(process)
                _send(process, (factory, tuple(worker_args)))
        except BaseException:
            self.close()
            raise

    def __len__(self) -> int:
        return len(self._processes)

    def __enter__(self) -> WorkerGroup:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def start(self, method: str, args: Sequence[tuple]) -> None:
        """Have worker ``i`` call ``method(*args[i])`` on its object; returns at once."""
        if len(args) != len(self._processes):
            raise ValueError(f"{len(args)} argument tuples for {len(self._processes)} workers")
        for process, call_args in zip(self._processes, args, strict=True):
            _send(process, (method, tuple(call_args)))

    def results(self) -> list:
        """What the calls of :meth:`start` returned, in worker order.

        Every worker's answer is read before an error is raised (the first worker's first),
        so the group stays in step for a caller that catches it.
        """
        out, errors = [], []
        for process in self._processes:
            try:
                ok, value = pickle.load(process.stdout)
            except EOFError:
                ok, value = False, RuntimeError(f"a worker process exited (code {process.wait()})")
            (out if ok else errors).append(value)
        if errors:
            raise errors[0]
        return out

    def call(self, method: str, args: Sequence[tuple]) -> list:
        """:meth:`start` and :meth:`results` in one."""
        self.start(method, args)
        return self.results()

    def close(self) -> None:
        """Ask every worker to exit; kill those still running 10 s later."""
        for process in self._processes:
            with contextlib.suppress(OSError):
                _send(process, None)
            with contextlib.suppress(OSError):
                process.stdin.close()
        for process in self._processes:
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
            process.stdout.close()
        self._processes = []


def _send(process: subprocess.Popen, message: Any) -> None:
    pickle.dump(message, process.stdin)
    process.stdin.flush()


_SERVE = "from sbi_churn.parallel import _serve; _serve()"


def _serve() -> None:
    """A worker of :class:`WorkerGroup`: build the object, then answer calls until told to stop.

    The first message is ``(factory, args)``; each later one ``(method, args)``, answered with
    ``(True, result)`` or ``(False, exception)``; ``None`` (or the caller's end) stops it.
    """
    stdin, stdout = sys.stdin.buffer, sys.stdout.buffer
    sys.stdout = sys.stderr  # stray prints must not corrupt the pickles
    try:
        try:
            factory, args = pickle.load(stdin)
            target, failure = factory(*args), None
        except Exception as error:  # reported as the answer to every call
            target, failure = None, _with_traceback(error)
        while (message := pickle.load(stdin)) is not None:
            method, call_args = message
            try:
                if failure is not None:
                    raise failure
                reply = pickle.dumps((True, getattr(target, method)(*call_args)))
            except Exception as error:
                reply = _error_reply(error if error is failure else _with_traceback(error))
            stdout.write(reply)
            stdout.flush()
    except (EOFError, BrokenPipeError, KeyboardInterrupt):
        pass  # the caller is gone or interrupted (Ctrl-C reaches every process of the group)


def _with_traceback(error: Exception) -> Exception:
    error.add_note("in a worker process:\n" + "".join(traceback.format_exception(error)))
    return error


def _error_reply(error: Exception) -> bytes:
    try:
        return pickle.dumps((False, error))
    except Exception:  # an exception that does not pickle still reaches the caller, as text
        return pickle.dumps((False, RuntimeError(f"{type(error).__name__}: {error}")))
