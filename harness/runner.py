"""Run several paper cases in parallel processes, each writing its CSV and plots."""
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


def run_case_to_files(case_name: str, slot: int, fmus: dict, stop_time: float, step: float, out_dir: str,
                      csv_interval: float, tolerance: float, tracker_gain: float) -> dict:
    """Run one case, write ``<case>.csv`` and its plots, return its summary."""
    from .evaluate import evaluate_case
    from .paper_cases import run_paper_case
    from .report import plot_identification, plot_trajectory, write_csv

    case = PAPER_CASES[case_name]
    out = Path(out_dir)

    def progress(k, n):
        if _PROGRESS is not None:
            _PROGRESS[slot] = k

    record = run_paper_case(case, fmus, stop_time=stop_time, step=step, progress=progress,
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
    workers = max(1, min(len(cases), workers or os.cpu_count() or 1))
    n_steps = int(round(stop_time / step))
    ctx = mp.get_context("spawn")  # a clean interpreter per worker: pythonfmu FMUs share the host's
    progress = ctx.Array("q", len(cases), lock=False)
    bar = None
    if show_progress:
        from tqdm import tqdm
        # disable=None: a bar on a terminal, nothing in logs and CI
        bar = tqdm(total=n_steps * len(cases), unit="step", unit_scale=True, desc="co-simulating", smoothing=0.1,
                   disable=None)
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                             initargs=(progress,)) as pool:
        futures = [pool.submit(run_case_to_files, c.name, i, {k: str(v) for k, v in fmus.items()}, stop_time, step,
                               str(out_dir), csv_interval, tolerance, tracker_gain) for i, c in enumerate(cases)]
        while not all(f.done() for f in futures):
            time.sleep(0.5)
            if bar is not None:
                bar.n = sum(progress[i] for i in range(len(cases)))
                bar.refresh()
        summaries = [f.result() for f in futures]
    if bar is not None:
        bar.n = bar.total
        bar.refresh()
        bar.close()
    return summaries
