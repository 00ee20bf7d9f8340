"""``rise-cbf sweep``: run a grid or a random sample of scenario runs on dask.distributed.

How a sweep runs
----------------
1. The specification (:mod:`rise_cbf.harness.sweep.spec`) is expanded into points, and every
   (scenario, FMI version) pair's FMUs are built once on the client
   (:func:`rise_cbf.harness.runs.scenario_run.build_scenario_fmus`, into ``<out>/fmus``); the varied
   names and values are checked against the FMUs' model descriptions before any cluster
   starts.
2. A ``LocalCluster`` (``processes=True``, one thread per worker) is started, or the client
   connects to ``--scheduler tls://host:port`` (Dask's TLS security; plain ``tcp://`` only
   to this machine unless ``--allow-insecure-remote``: :mod:`rise_cbf.harness.sweep.security`). The FMUs' bytes are scattered to every
   worker (``broadcast=True``, content-addressed by SHA-256), so the workers need no
   shared disk, only this package installed (the scheduler too: it unpickles the task
   graph); each worker writes every FMU once into its own cache folder
   (:class:`rise_cbf.harness.sweep.worker.SweepWorker`).
3. One task per point (:func:`rise_cbf.harness.sweep.worker.run_point_task`) runs
   :func:`rise_cbf.harness.runs.scenario_run.run_scenario` (SSP written to a temporary file, run with the
   point's engine) and returns a flat row: the point's parameters, the verdict keys
   (:data:`rise_cbf.harness.sweep.report.VERDICT_KEYS`), ``task_s`` and the worker's address. A
   point that raises becomes a row with ``completed = False`` and
   ``error = "<Type>: <message>"``; a task lost with its worker (e.g. a crash in an FMU)
   is reported the same way from the future's exception. The others complete.
4. ``<out>/sweep.csv`` (and ``sweep.parquet`` when pandas and pyarrow are importable),
   ``<out>/sweep.json`` (spec, cluster, timings, failures, skipped combinations) and
   ``<out>/sweep_<param>.png`` for every varied numeric parameter. While the points run,
   each finished row is appended to ``<out>/points.jsonl`` (one JSON object per line,
   flushed), so a sweep whose client is killed outright keeps the points that finished.

The worker side (what each worker process keeps between tasks, the task itself, and
where FMU instance reuse plugs in) is :mod:`rise_cbf.harness.sweep.worker`.
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
import sys
import time
from pathlib import Path
from typing import Callable, Optional

import dask
import distributed
from distributed import Client, LocalCluster, as_completed
from tqdm import tqdm

from rise_cbf.harness.runs.processes import INTERRUPTED
from rise_cbf.harness.runs.scenario_run import build_scenario_fmus, check_backend
from rise_cbf.harness.sweep.report import plot_sweep, write_csv, write_parquet
from rise_cbf.harness.sweep.security import scheduler_security
from rise_cbf.harness.sweep.spec import FmuParameters, SweepSpec, check_against_fmus, point_run
from rise_cbf.harness.sweep.worker import PLUGIN_NAME, SweepWorkerPlugin, failed_row, run_point_task


def build_fmus(spec: SweepSpec, fmu_dir: Path) -> dict:
    """{(scenario, fmi, interface): {role: path}} for every swept scenario and runnable FMI
    version and plant interface, each set built once (the Python backend's FMUs serve both
    interfaces; the native plant is co-simulation only, so a native model-exchange point
    gets the Python plant)."""
    valid, _ = spec.combinations()
    pairs = sorted({(fmi, interface) for _, _, fmi, interface in valid})
    out = {}
    for s in spec.scenarios:
        for fmi, interface in pairs:
            shared = (s, fmi, "cs" if interface == "me" else "me")
            if spec.backend != "native" and shared in out:
                out[s, fmi, interface] = out[shared]
                continue
            out[s, fmi, interface] = {role: Path(p) for role, p in build_scenario_fmus(
                spec.scenario(s), fmu_dir, fmi, backend=spec.backend, interface=interface).items()}
    return out


def start_local_cluster(workers: Optional[int] = None):
    """A ``LocalCluster`` of ``workers`` processes (default: one per core), one thread each,
    the scheduler's HTTP server on a free port, no worker profiler, dask's own logging at ERROR level.

    A task whose worker dies (a crash inside an FMU) is retried on other workers up to
    dask's ``distributed.scheduler.allowed-failures`` times (3) and then reported as
    ``KilledWorker``. A lower limit is not safer: the tasks merely assigned to a dying
    worker count a failure too, so with a limit of 1 a healthy point was lost with a
    crashing one (measured).
    """
    n = workers or os.cpu_count() or 1
    # the workers' statistical profiler samples the running thread's stack every 10 ms: about
    # 7 % of a point's time in these pure-Python FMUs (measured), and nobody reads it here
    with dask.config.set({"distributed.worker.profile.enabled": False}):
        # dashboard_address=":0": the scheduler still serves HTTP; any free port, never a clash with 8787
        return LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                            silence_logs=logging.ERROR)


class ClusterError(RuntimeError):
    """The scheduler cannot be reached, or it has no workers."""


#: How long to wait for a scheduler's connection and for its first worker, s.
CLUSTER_TIMEOUT = 60

#: Each finished point's row as one JSON line, appended as it finishes (in ``<out>``).
JOURNAL = "points.jsonl"


def _connect(address: str, security=None):
    """A client of the scheduler at ``address`` (``security``: a :class:`distributed.Security`
    for tls://, see :mod:`rise_cbf.harness.sweep.security`)."""
    try:
        return Client(address, timeout=f"{CLUSTER_TIMEOUT}s", security=security)
    except (OSError, TimeoutError) as err:
        raise ClusterError(f"--scheduler: got {address!r}, which did not answer within {CLUSTER_TIMEOUT} s "
                           f"({type(err).__name__}: {err}), expected a running dask scheduler") from None


def _wait_for_workers(client) -> None:
    try:
        client.wait_for_workers(1, timeout=CLUSTER_TIMEOUT)
    except TimeoutError:
        raise ClusterError(f"scheduler {client.scheduler.address}: got no workers within {CLUSTER_TIMEOUT} s, "
                           "expected at least one (dask worker ADDRESS --nthreads 1)") from None


def _cluster_info(client, local: bool) -> dict:
    info = client.scheduler_info()
    workers = info.get("workers", {})
    return {"kind": "local" if local else "remote", "scheduler": client.scheduler.address,
            "workers": len(workers), "threads": sum(w.get("nthreads", 0) for w in workers.values()),
            "worker_addresses": sorted(workers), "dask": dask.__version__, "distributed": distributed.__version__}


def ship_fmus(client, fmus: dict) -> dict:
    """Scatter every distinct FMU's bytes to all workers; {(scenario, fmi, interface): {role: file}}
    with ``file = {"name", "sha256", "data": Future}``."""
    blobs, files = {}, {}
    for key, roles in fmus.items():
        files[key] = {}
        for role, path in roles.items():
            data = Path(path).read_bytes()
            sha = hashlib.sha256(data).hexdigest()
            blobs.setdefault(sha, data)
            files[key][role] = {"name": Path(path).name, "sha256": sha}
    shas = list(blobs)
    futures = dict(zip(shas, client.scatter([blobs[s] for s in shas], broadcast=True, hash=True)))
    for roles in files.values():
        for f in roles.values():
            f["data"] = futures[f["sha256"]]
    return files


def run_sweep(spec: SweepSpec, out_dir: Path, client=None, scheduler: Optional[str] = None,
              workers: Optional[int] = None, show_progress: bool = True,
              log: Optional[Callable[[str], None]] = None, security=None,
              allow_insecure_remote: bool = False) -> dict:
    """Run every point of ``spec`` on a dask cluster and write the outputs.

    Parameters
    ----------
    spec : SweepSpec
    out_dir : Path
        Where ``sweep.csv``, ``sweep.json``, the plots and ``fmus/`` go.
    client : distributed.Client, optional
        An existing client (left open). Otherwise one is made for ``scheduler`` (an address
        such as ``tls://host:8786``, connected with ``security``) or for a new
        :func:`start_local_cluster` of ``workers`` processes, and closed at the end.
    security : distributed.Security, optional
        For a ``tls://`` scheduler (:func:`rise_cbf.harness.sweep.security.scheduler_security`).
    allow_insecure_remote : bool
        Accept a plain ``tcp://`` scheduler that is not on this machine (refused otherwise,
        with :class:`rise_cbf.harness.sweep.security.SchedulerSecurityError`, before anything runs).
    show_progress : bool
        A tqdm bar over the completed points (on a terminal).
    log : callable, optional
        ``log(message)`` once the points are checked and the cluster is up.

    Returns
    -------
    dict
        ``rows`` (one per point, in point order), ``failures``, ``skipped``, ``cluster``,
        ``timings``, ``files`` (what was written), ``spec``.

    Raises
    ------
    SpecError
        Before any cluster starts: no runnable combination, unknown parameter names,
        values of the wrong type.
    ClusterError
        The scheduler does not answer, or has no worker within :data:`CLUSTER_TIMEOUT`.
    """
    if scheduler and client is None and security is None:
        security = scheduler_security(scheduler, allow_insecure_remote=allow_insecure_remote)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    _, skipped = spec.combinations()
    points = spec.points()
    check_backend(spec.backend)  # a C compiler and CasADi for 'native', before anything is built
    fmus = build_fmus(spec, out / "fmus")
    converters = check_against_fmus(spec, {(s, fmi): FmuParameters.from_fmus(v) for (s, fmi, _), v in fmus.items()})
    runs = [point_run(p, spec, converters) for p in points]
    t_built = time.perf_counter()
    cluster = own_client = None
    try:
        if client is None:
            if scheduler:
                client = own_client = _connect(scheduler, security)
            else:
                cluster = start_local_cluster(workers)
                client = own_client = Client(cluster)
        _wait_for_workers(client)
        info = _cluster_info(client, local=cluster is not None)
        if info["threads"] > info["workers"]:
            info["warning"] = (f"got {info['threads']} threads on {info['workers']} workers, expected one thread per "
                               "worker (dask worker --nthreads 1): pythonfmu FMUs share their process's interpreter")
        client.register_plugin(SweepWorkerPlugin(), name=PLUGIN_NAME)
        t_cluster = time.perf_counter()
        if log is not None:
            log(f"running {len(points)} point{'s' if len(points) != 1 else ''} ({spec.kind}) of "
                f"{', '.join(spec.scenarios)} on {'a LocalCluster' if cluster is not None else info['scheduler']} "
                f"of {info['workers']} workers ({info['threads']} threads)")
        files = ship_fmus(client, fmus)
        t_shipped = time.perf_counter()
        rows = _run_points(client, points, runs, files, show_progress, out / JOURNAL)
        t_ran = time.perf_counter()
        info["worker_peak_rss_mib"] = _worker_peak_rss(client)
        del files
    finally:
        if own_client is not None:
            own_client.close()
        if cluster is not None:
            cluster.close()
    result = {"spec": spec.to_dict(), "rows": rows, "cluster": info,
              "skipped": [{"mode": c[0], "tool": c[1], "fmi": c[2], "interface": c[3], "reason": r}
                          for c, r in skipped]}
    result["failures"] = [{k: r.get(k) for k in ("point", "scenario", "mode", "tool", "fmi", "interface", "error")}
                          | {a: r.get(a) for a in spec.axis_names()} for r in rows if not r.get("completed")]
    result["timings"] = _timings(rows, t_start, t_built, t_cluster, t_shipped, t_ran, info)
    result["files"] = _write_outputs(result, spec, out)
    result["timings"]["total_s"] = round(time.perf_counter() - t_start, 3)
    _write_json(result, out / "sweep.json")
    return result


def _run_points(client, points: list, runs: list, files: dict, show_progress: bool, journal: Path) -> list:
    """Run the points; each finished row is also appended to ``journal`` (one JSON line,
    flushed) as it arrives, so a sweep killed outright keeps what it finished."""
    bar = None
    if show_progress:
        bar = tqdm(total=len(points), unit="point", desc="sweeping", disable=None)
    token = hashlib.sha256(f"{time.time_ns()}-{os.getpid()}".encode()).hexdigest()[:8]
    futures = {}
    for point, run in zip(points, runs):
        fut = client.submit(run_point_task, point, run, files[point["scenario"], point["fmi"], point["interface"]],
                            key=f"rise-cbf-point-{point['point']}-{token}", pure=False)
        futures[fut] = point
    rows = {}
    log = open(journal, "w", encoding="utf-8")
    try:
        for fut in as_completed(list(futures)):
            point = futures[fut]
            try:
                rows[point["point"]] = fut.result()
            except Exception as err:  # the task itself was lost (worker died, cancelled): report it
                row = failed_row(point, err)
                row["worker"] = None
                rows[point["point"]] = row
            log.write(json.dumps(rows[point["point"]], default=_json_value) + "\n")
            log.flush()
            if bar is not None:
                bar.update(1)
                bar.set_postfix(failed=sum(1 for r in rows.values() if not r.get("completed")), refresh=False)
            fut.release()
    except KeyboardInterrupt:
        # Ctrl-C: keep what finished, cancel the rest and report each as not run
        pending = [f for f, p in futures.items() if p["point"] not in rows]
        client.cancel(pending)
        print(f"\n{INTERRUPTED}: {len(rows)} of {len(points)} points finished; writing them", file=sys.stderr)
        for fut in pending:
            point = futures[fut]
            row = failed_row(point, KeyboardInterrupt())
            row.update(error=f"{INTERRUPTED} before this point finished", worker=None)
            rows[point["point"]] = row
    finally:
        log.close()
        if bar is not None:
            bar.close()
    return [rows[p["point"]] for p in points]


def _peak_rss_mib() -> float:
    import resource  # POSIX only: on Windows this raises, and _worker_peak_rss reports None

    return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1)  # Linux: KiB


def _worker_peak_rss(client) -> dict:
    """{worker address: peak RSS in MiB} over the worker's life so far (None if unavailable)."""
    try:
        return client.run(_peak_rss_mib)
    except Exception:  # a worker that left, or a platform without getrusage
        return None


def _timings(rows, t_start, t_built, t_cluster, t_shipped, t_ran, info) -> dict:
    n = len(rows)
    run_s = t_ran - t_shipped
    tasks = [r["task_s"] for r in rows if r.get("task_s") is not None]
    ran = [r for r in rows if r.get("task_s") is not None and r.get("wall_s") is not None]
    mean = lambda v: round(sum(v) / len(v), 4) if v else None  # noqa: E731
    out = {"points": n, "build_s": round(t_built - t_start, 3), "cluster_s": round(t_cluster - t_built, 3),
           "ship_s": round(t_shipped - t_cluster, 3), "run_s": round(run_s, 3),
           "points_per_s": round(n / run_s, 3) if run_s > 0 else None,
           "mean_task_s": mean(tasks), "mean_simulation_s": mean([r["wall_s"] for r in ran])}
    if ran:
        # in the task but not in the record's wall time (points that ran): what run_scenario does
        # around the co-simulation loop (SSP write and read, FMU extraction, verdicts)
        out["mean_task_overhead_s"] = round(mean([r["task_s"] - r["wall_s"] for r in ran]), 4)
    if tasks and info.get("threads"):
        # scheduling and transfer: the cluster's time per point beyond the tasks' own
        out["mean_dispatch_overhead_s"] = round(run_s * info["threads"] / n - mean(tasks), 4)
    return out


def _write_outputs(result: dict, spec: SweepSpec, out: Path) -> dict:
    rows = result["rows"]
    files = {"csv": write_csv(rows, out / "sweep.csv").name}
    parquet = write_parquet(rows, out / "sweep.parquet")
    files["parquet"] = parquet.name if parquet else None
    files["plots"] = [p.name for p in plot_sweep(rows, spec.varied(), out, spec.kind)]
    files["json"] = "sweep.json"
    files["journal"] = JOURNAL
    return files


def _json_value(v):
    return list(v) if isinstance(v, tuple) else str(v)


def _write_json(result: dict, path: Path) -> None:
    doc = {k: result[k] for k in ("spec", "cluster", "timings", "files", "skipped", "failures")}
    with open(path, "w") as fh:
        json.dump(doc, fh, indent=2, default=_json_value)
        fh.write("\n")
