"""Run tasks in parallel processes with one shared progress bar.

:func:`run_in_processes` is the one pool loop of the harness (``rise-cbf paper``, ``run``
and ``matrix`` through :mod:`rise_cbf.harness.runs.jobs`)."""
from __future__ import annotations

import copy
import multiprocessing as mp
import os
import pickle
import signal
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Optional, Sequence

from tqdm import tqdm

_PROGRESS = None  # shared array of completed steps, one slot per case (set in each worker)
_STOP = None  # shared flag: the user pressed Ctrl-C in the parent (set in each worker)

#: How an interrupted run's error message starts (the master's, and a task never started).
INTERRUPTED = "interrupted by the user"


class RunNotStarted(RuntimeError):
    """A task that was still queued when the user interrupted the runs."""


class TaskError(RuntimeError):
    """An exception a task raised that cannot cross the process boundary as itself (it
    does not pickle, or loses its message on the way): its type's name and its message.

    Attributes
    ----------
    type_name : str
        The name of the original exception's type.
    message : str
        ``str()`` of the original exception.
    """

    def __init__(self, type_name: str, message: str):
        self.type_name, self.message = type_name, message
        super().__init__(message)

    def __reduce__(self):
        return TaskError, (self.type_name, self.message)


def portable_error(err: BaseException) -> BaseException:
    """``err`` itself when it pickles and its reconstruction keeps its type and message,
    else a :class:`TaskError` with both. The reconstruction is ``copy.deepcopy``, which
    rebuilds the exception through the same ``__reduce_ex__`` as unpickling, without
    loading bytes."""
    try:
        pickle.dumps(err)
        back = copy.deepcopy(err)
        if type(back) is type(err) and str(back) == str(err):
            return err
    except Exception:  # noqa: BLE001 - any failure to pickle or unpickle: send the text
        pass
    return TaskError(type(err).__name__, str(err))


def error_text(err: BaseException) -> str:
    """``"TypeName: message"`` of a task's exception (the original type for a :class:`TaskError`)."""
    name = err.type_name if isinstance(err, TaskError) else type(err).__name__
    return f"{name}: {err}"


def _call_portably(task, slot, *args):
    """``task(slot, *args)`` in a worker, its exception made :func:`portable_error` (an
    exception the parent cannot unpickle would break the whole pool and lose its message)."""
    try:
        return task(slot, *args)
    except Exception as err:  # noqa: BLE001 - re-raised, in a form that survives the pool
        portable = portable_error(err)
        if portable is err:
            raise
        raise portable from None


def _init_worker(progress, stop):
    global _PROGRESS, _STOP
    _PROGRESS, _STOP = progress, stop
    # Ctrl-C is the parent's to handle: it sets _STOP, and each task stops at its next
    # progress report with a partial record and writes its files (a SIGINT delivered
    # to the worker itself could land in the middle of writing them)
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def progress_callback(slot: int):
    """``progress(k, n)`` for a task: records k steps done in the shared array, and
    raises KeyboardInterrupt (which the master turns into a partial record) once the
    user has interrupted the runs."""
    def progress(k, n):
        if _PROGRESS is not None:
            _PROGRESS[slot] = k
        if _STOP is not None and _STOP.value and k < n:
            raise KeyboardInterrupt
    return progress


def was_interrupted(summaries: Sequence[dict]) -> bool:
    """True when any run stopped because the user interrupted it (or never started)."""
    return any(str(s.get("error") or "").startswith(INTERRUPTED) for s in summaries)


def run_in_processes(task, arguments: Sequence[tuple], total_steps: int, workers: Optional[int] = None,
                     show_progress: bool = True) -> list:
    """Call ``task(slot, *args)`` for each args tuple in up to ``workers`` spawned processes.

    Tasks report progress with :func:`progress_callback` (their ``slot``); a tqdm bar of
    ``total_steps`` shows it on a terminal. Returns one ``(result, error)`` per task, in
    order; ``error`` is the exception a task raised (None otherwise).

    Ctrl-C: the queued tasks are cancelled (their error is :class:`RunNotStarted`), the
    running ones stop at their next progress report and return what they recorded (their
    files are written); a second Ctrl-C abandons them.
    """
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ValueError(f"workers: got {workers!r}, expected an integer >= 1 (or None: one per core)")
    workers = max(1, min(len(arguments), workers or os.cpu_count() or 1))
    ctx = mp.get_context("spawn")  # a clean interpreter per worker: pythonfmu FMUs share the host's
    progress = ctx.Array("q", len(arguments), lock=False)
    stop = ctx.Value("b", 0, lock=False)
    bar = None
    if show_progress:
        # disable=None: a bar on a terminal, nothing in logs and CI
        bar = tqdm(total=total_steps, unit="step", unit_scale=True, desc="co-simulating", smoothing=0.1,
                   disable=None)
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                               initargs=(progress, stop))
    try:
        futures = [pool.submit(_call_portably, task, i, *args) for i, args in enumerate(arguments)]
        while not all(f.done() for f in futures):
            try:
                time.sleep(0.5)
            except KeyboardInterrupt:
                if stop.value:  # the second Ctrl-C: abandon the runs
                    for proc in list(getattr(pool, "_processes", {}).values()):
                        proc.terminate()
                    raise
                stop.value = 1
                for f in futures:
                    f.cancel()
                print(f"\n{INTERRUPTED}: stopping the runs in progress and writing what they recorded "
                      "(Ctrl-C again to abandon them)", file=sys.stderr, flush=True)
            if bar is not None:
                bar.n = sum(progress[i] for i in range(len(arguments)))
                bar.refresh()
    finally:
        pool.shutdown(wait=not stop.value or all(f.done() for f in futures), cancel_futures=True)
    if bar is not None:
        bar.n = bar.total
        bar.refresh()
        bar.close()
    outcomes = []
    for f in futures:
        if f.cancelled():
            outcomes.append((None, RunNotStarted(f"{INTERRUPTED} before this run started")))
        elif f.exception() is not None:
            outcomes.append((None, f.exception()))
        else:
            outcomes.append((f.result(), None))
    return outcomes
