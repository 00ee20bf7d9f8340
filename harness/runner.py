"""Run tasks in parallel processes with one shared progress bar; the paper cases' task.

:func:`run_in_processes` is the one pool loop of the harness (``rise-cbf paper`` here,
``rise-cbf run`` and ``matrix`` in :mod:`harness.scenario_jobs`)."""
from __future__ import annotations

import multiprocessing as mp
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Optional, Sequence

from plants.paper_system import TRACKER_GAIN

from .paper_cases import PAPER_CASES, PaperCase

_PROGRESS = None  # shared array of completed steps, one slot per case (set in each worker)


def _init_worker(progress):
    global _PROGRESS
    _PROGRESS = progress


def progress_callback(slot: int):
    """``progress(k, n)`` for a task: records k steps done in the shared array."""
    def progress(k, n):
        if _PROGRESS is not None:
            _PROGRESS[slot] = k
    return progress


def run_in_processes(task, arguments: Sequence[tuple], total_steps: int, workers: Optional[int] = None,
                     show_progress: bool = True) -> list:
    """Call ``task(slot, *args)`` for each args tuple in up to ``workers`` spawned processes.

    Tasks report progress with :func:`progress_callback` (their ``slot``); a tqdm bar of
    ``total_steps`` shows it on a terminal. Returns one ``(result, error)`` per task, in
    order; ``error`` is the exception a task raised (None otherwise).
    """
    workers = max(1, min(len(arguments), workers or os.cpu_count() or 1))
    ctx = mp.get_context("spawn")  # a clean interpreter per worker: pythonfmu FMUs share the host's
    progress = ctx.Array("q", len(arguments), lock=False)
    bar = None
    if show_progress:
        from tqdm import tqdm
        # disable=None: a bar on a terminal, nothing in logs and CI
        bar = tqdm(total=total_steps, unit="step", unit_scale=True, desc="co-simulating", smoothing=0.1,
                   disable=None)
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                             initargs=(progress,)) as pool:
        futures = [pool.submit(task, i, *args) for i, args in enumerate(arguments)]
        while not all(f.done() for f in futures):
            time.sleep(0.5)
            if bar is not None:
                bar.n = sum(progress[i] for i in range(len(arguments)))
                bar.refresh()
    if bar is not None:
        bar.n = bar.total
        bar.refresh()
        bar.close()
    return [(None, f.exception()) if f.exception() is not None else (f.result(), None) for f in futures]


def run_case_to_files(slot: int, case_name: str, fmus: dict, stop_time: float, step: float, out_dir: str,
                      csv_interval: float, tolerance: float, tracker_gain: float) -> dict:
    """Run one case, write ``<case>.csv`` and its plots, return its summary."""
    from .evaluate import evaluate_case
    from .paper_cases import run_paper_case
    from .report import plot_identification, plot_trajectory, write_csv

    case = PAPER_CASES[case_name]
    out = Path(out_dir)

    record = run_paper_case(case, fmus, stop_time=stop_time, step=step, progress=progress_callback(slot),
                            tracker_parameters={"gain": tracker_gain})
    summary = evaluate_case(case, record, step, stop_time, tolerance=tolerance)
    summary["tracker_gain"] = float(tracker_gain)
    if len(record.t) >= 3:
        write_csv(record, out / f"{case.name}.csv", every=max(1, int(round(csv_interval / step))))
        summary["plots"] = [plot_trajectory(record, summary, out / f"{case.name}_trajectory.png").name,
                            plot_identification(record, summary, out / f"{case.name}_dtilde.png").name]
        summary["csv"] = f"{case.name}.csv"
    summary["fmu_log_tail"] = {k: v[-10:] for k, v in record.logs.items() if v}
    return summary


def run_cases(cases: Sequence[PaperCase], fmus: dict, stop_time: float, step: float, out_dir: Path,
              workers: Optional[int] = None, csv_interval: float = 0.01, tolerance: float = 0.01,
              show_progress: bool = True, tracker_gain: float = TRACKER_GAIN) -> list:
    """Run the cases in up to ``workers`` processes (default: one per core); summaries in case order."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fmu_paths = {k: str(v) for k, v in fmus.items()}
    outcomes = run_in_processes(run_case_to_files, [(c.name, fmu_paths, stop_time, step, str(out_dir), csv_interval,
                                                     tolerance, tracker_gain) for c in cases],
                                int(round(stop_time / step)) * len(cases), workers, show_progress)
    for _, error in outcomes:
        if error is not None:
            raise error
    return [result for result, _ in outcomes]
