"""The worker side of ``rise-cbf sweep``: what each dask worker process keeps between
tasks, and the task that runs one point.

Instance reuse
--------------
Every worker process holds one :class:`SweepWorker` (made by :class:`SweepWorkerPlugin` when
the client registers it, or lazily by :func:`worker_state` outside dask), which outlives the
tasks. Its ``engine_state`` is an :class:`rise_cbf.harness.fmi.instance_pool.InstancePool`: the fmpy
engine takes each point's instances from it (``reset``, then initialized with the point's
parameters) and gives them back after a completed run; :meth:`SweepWorker.close`, called
by the plugin's ``teardown`` before the worker process exits, closes them (pythonfmu's
libraries must be finalized before they are unloaded). libcosim points make their own.

The worker runs one task at a time (one thread per worker, see
:func:`rise_cbf.harness.sweep.run.start_local_cluster`); a cache shared by several threads of one worker
would need a lock or one cache per thread.
"""
from __future__ import annotations

import dataclasses
import hashlib
import os
import tempfile
import threading
import time
from pathlib import Path
from typing import Optional

from distributed import get_worker
from distributed.diagnostics.plugin import WorkerPlugin
from rise_cbf.rise_cbf_filter.system import load_description

from rise_cbf.scenarios.library import SCENARIOS

from rise_cbf.harness.fmi.instance_pool import InstancePool
from rise_cbf.harness.runs.scenario_run import RunOptions, run_scenario
from rise_cbf.harness.sweep.report import VERDICT_KEYS

#: Name of the worker plugin (re-registering it replaces the previous one).
PLUGIN_NAME = "rise-cbf-sweep"
#: Gains copied from the run's summary into rows that do not vary them.
GAIN_KEYS = ("alpha", "beta", "k_d", "d_bar", "k_b")


class SweepWorker:
    """What one worker process keeps between tasks.

    Parameters
    ----------
    cache_dir : Path
        Where the FMUs shipped to this worker are written, one folder per content hash.

    Attributes
    ----------
    engine_state : InstancePool
        The FMU instances this worker reuses between points (see the module docstring).
    points_run : int
        Tasks this worker has run.
    """

    def __init__(self, cache_dir: Path):
        self.cache_dir = Path(cache_dir)
        self.engine_state = InstancePool()
        self.points_run = 0
        self._paths = {}
        self._systems = {}
        self._lock = threading.Lock()

    def system_of(self, description: Path):
        """The loaded description, loaded once per file content (a sweep's points share it)."""
        path = Path(description).resolve()
        key = (path, hashlib.sha256(path.read_bytes()).hexdigest())
        with self._lock:
            system = self._systems.get(key)
        if system is None:
            system = load_description(path)
            with self._lock:
                self._systems[key] = system
        return system

    def fmu_paths(self, files: dict) -> dict:
        """{role: local path} of the point's FMUs, writing each content hash once.

        Parameters
        ----------
        files : dict
            {role: {"name": file name, "sha256": hex digest, "data": bytes}}.
        """
        out = {}
        with self._lock:
            for role, f in files.items():
                key = (f["sha256"], f["name"])
                path = self._paths.get(key)
                if path is None or not path.is_file():
                    path = self._write(f)
                    self._paths[key] = path
                out[role] = path
        return out

    def _write(self, f: dict) -> Path:
        folder = self.cache_dir / f["sha256"][:20]
        path = folder / f["name"]
        if path.is_file():
            return path
        digest = hashlib.sha256(f["data"]).hexdigest()
        if digest != f["sha256"]:
            raise RuntimeError(f"FMU {f['name']}: got content with SHA-256 {digest[:12]}..., expected "
                               f"{f['sha256'][:12]}... (corrupted in transfer)")
        folder.mkdir(parents=True, exist_ok=True)
        partial = folder / f".{f['name']}.{os.getpid()}.{threading.get_ident()}.part"
        partial.write_bytes(f["data"])
        os.replace(partial, path)  # atomic: workers sharing a disk never see half a file
        return path

    def run_point(self, point: dict, run: dict, files: dict) -> dict:
        """Run one point; a flat row (the point, the verdicts, ``task_s``)."""
        t0 = time.perf_counter()
        self.points_run += 1
        scenario = run.get("definition") or SCENARIOS[point["scenario"]]  # a user's own travels with the run
        if run["x0"] is not None or run["plant"]:
            scenario = dataclasses.replace(scenario, x0=run["x0"] if run["x0"] is not None else scenario.x0,
                                           plant_parameters={**scenario.plant_parameters, **run["plant"]})
        options = RunOptions(fmi=point["fmi"], interface=point["interface"], mode=point["mode"],
                             stop_time=point["stop_time"], step=point["step"],
                             controller_parameters=dict(run["controller"]), tool=point["tool"],
                             bound=point.get("bound"), sensor_noise=float(point.get("sensor_noise") or 0.0),
                             noise_seed=int(point.get("noise_seed") or 0), backend=point.get("backend", "python"))
        _, summary = run_scenario(scenario, self.fmu_paths(files), options, pool=self.engine_state,
                                  system=self.system_of(scenario.description))
        row = dict(point)
        for key in GAIN_KEYS:
            row.setdefault(key, summary.get(key))
        row.update({k: summary.get(k) for k in VERDICT_KEYS})
        if options.backend != "python":  # which loop stepped the native FMUs (C unless a worker has no gcc)
            row["stepping_loop"] = summary.get("stepping_loop")
        row["task_s"] = round(time.perf_counter() - t0, 4)
        return row

    def close(self) -> None:
        """Release what the worker holds (the engine state, when there is one)."""
        state, self.engine_state = self.engine_state, None
        if state is not None and hasattr(state, "close"):
            state.close()


_STATE: Optional[SweepWorker] = None


def worker_state() -> SweepWorker:
    """This process's :class:`SweepWorker` (made on first use when no plugin made it)."""
    global _STATE
    if _STATE is None:
        _STATE = SweepWorker(Path(tempfile.gettempdir()) / f"rise-cbf-sweep-fmus-{os.getuid()}")
    return _STATE


class SweepWorkerPlugin(WorkerPlugin):
    """Make the worker's :class:`SweepWorker` at worker start (FMU cache in the worker's
    local directory, removed with it) and close it at worker shutdown."""

    def setup(self, worker):
        global _STATE
        if _STATE is not None:
            _STATE.close()
        _STATE = SweepWorker(Path(worker.local_directory) / "rise-cbf-fmus")

    def teardown(self, worker):
        global _STATE
        if _STATE is not None:
            _STATE.close()
            _STATE = None


def _error_text(err: BaseException) -> str:
    return f"{type(err).__name__}: {err}"


def failed_row(point: dict, err: BaseException, task_s: Optional[float] = None) -> dict:
    """The row of a point that raised: its parameters, ``completed = False``, ``error``."""
    row = dict(point)
    row.update({k: None for k in VERDICT_KEYS})
    row.update(completed=False, error=_error_text(err), task_s=task_s)
    return row


def run_point_task(point: dict, run: dict, files: dict) -> dict:
    """The dask task: run one point on this worker; never raises for the point's own errors.

    Parameters
    ----------
    point : dict
        From :meth:`rise_cbf.harness.sweep.spec.SweepSpec.points`.
    run : dict
        Its overrides, from :func:`rise_cbf.harness.sweep.spec.point_run`.
    files : dict
        {role: {"name", "sha256", "data"}} (``data`` resolved from the scattered bytes).
    """
    t0 = time.perf_counter()
    state = worker_state()
    try:
        row = state.run_point(point, run, files)
    except Exception as err:  # one failed point must not sink the sweep: report it as a row
        row = failed_row(point, err, round(time.perf_counter() - t0, 4))
    row["worker"] = _worker_address()
    return row


def _worker_address() -> str:
    try:
        return get_worker().address
    except ValueError:  # not in a dask worker
        return f"pid {os.getpid()}"
