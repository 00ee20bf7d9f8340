"""Run tasks in parallel processes with one shared progress bar; the paper cases' task.

:func:`run_in_processes` is the one pool loop of the harness (``rise-cbf paper`` here,
``rise-cbf run`` and ``matrix`` in :mod:`harness.scenario_jobs`)."""
from __future__ import annotations

import multiprocessing as mp
import os
import signal
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Optional, Sequence

from plants.paper_system import TRACKER_GAIN

from .paper_cases import PAPER_CASES, PaperCase

_PROGRESS = None  # shared array of completed steps, one slot per case (set in each worker)
_STOP = None  # shared flag: the user pressed Ctrl-C in the parent (set in each worker)

#: How an interrupted run's error message starts (the master's, and a task never started).
INTERRUPTED = "interrupted by the user"


class RunNotStarted(RuntimeError):
    """A task that was still queued when the user interrupted the runs."""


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
    workers = max(1, min(len(arguments), workers or os.cpu_count() or 1))
    ctx = mp.get_context("spawn")  # a clean interpreter per worker: pythonfmu FMUs share the host's
    progress = ctx.Array("q", len(arguments), lock=False)
    stop = ctx.Value("b", 0, lock=False)
    bar = None
    if show_progress:
        from tqdm import tqdm
        # disable=None: a bar on a terminal, nothing in logs and CI
        bar = tqdm(total=total_steps, unit="step", unit_scale=True, desc="co-simulating", smoothing=0.1,
                   disable=None)
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                               initargs=(progress, stop))
    try:
        futures = [pool.submit(task, i, *args) for i, args in enumerate(arguments)]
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


def run_case_to_files(slot: int, case_name: str, fmus: dict, stop_time: float, step: float, out_dir: str,
                      csv_interval: float, tolerance: float, tracker_gain: float, tool: str = "fmpy",
                      coupling: Optional[str] = None) -> dict:
    """Run one case from its SSP (kept as ``ssp/paper-<case>.ssp``), write ``<case>.csv``
    and its plots, return its summary."""
    from .evaluate import evaluate_case
    from .paper_cases import run_paper_case
    from .report import plot_identification, plot_trajectory, write_csv

    case = PAPER_CASES[case_name]
    out = Path(out_dir)

    from .engines import resolve_coupling

    ssp = out / "ssp" / f"paper-{case.name}.ssp"
    record = run_paper_case(case, fmus, stop_time=stop_time, step=step, progress=progress_callback(slot),
                            tracker_parameters={"gain": tracker_gain}, tool=tool, coupling=coupling, ssp_path=ssp)
    summary = evaluate_case(case, record, step, stop_time, tolerance=tolerance)
    summary.update(tracker_gain=float(tracker_gain), tool=tool, coupling=resolve_coupling(tool, coupling),
                   ssp=str(ssp.relative_to(out)))
    if len(record.t) >= 3:
        write_csv(record, out / f"{case.name}.csv", every=max(1, int(round(csv_interval / step))))
        summary["plots"] = [plot_trajectory(record, summary, out / f"{case.name}_trajectory.png").name,
                            plot_identification(record, summary, out / f"{case.name}_dtilde.png").name]
        summary["csv"] = f"{case.name}.csv"
    summary["fmu_log_tail"] = {k: v[-10:] for k, v in record.logs.items() if v}
    return summary


def run_cases(cases: Sequence[PaperCase], fmus: dict, stop_time: float, step: float, out_dir: Path,
              workers: Optional[int] = None, csv_interval: float = 0.01, tolerance: float = 0.01,
              show_progress: bool = True, tracker_gain: float = TRACKER_GAIN, tool: str = "fmpy",
              coupling: Optional[str] = None) -> list:
    """Run the cases in up to ``workers`` processes (default: one per core); summaries in case order."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fmu_paths = {k: str(v) for k, v in fmus.items()}
    outcomes = run_in_processes(run_case_to_files, [(c.name, fmu_paths, stop_time, step, str(out_dir), csv_interval,
                                                     tolerance, tracker_gain, tool, coupling) for c in cases],
                                int(round(stop_time / step)) * len(cases), workers, show_progress)
    summaries = []
    for case, (result, error) in zip(cases, outcomes):
        if isinstance(error, RunNotStarted):
            result = {"case": case.name, "mode": case.mode, "completed": False, "error": str(error)}
        elif error is not None:
            raise error
        summaries.append(result)
    return summaries
