"""Step-cost benchmark: the controller in process, through its FMU, co-simulated by two engines.

Everything is measured in one process, one after the other, so the ratios between the
figures are meaningful on a shared machine (the absolute numbers are not portable):

(a)  the controller step: ``SafetyFilter.step`` in process (the baseline), the same
     description's ``ControllerCore.step`` in process (what the FMU runs, without FMI),
     the step through the controller FMU in an fmpy loop with the harness's raw ports
     (:class:`rise_cbf.harness.fmi.fmi2_instance.RealPort` / ``IntegerPort``), and through fmpy's
     ``FMU2Slave.setReal/getReal/getInteger/doStep``;
(b)  one co-simulation step of the three-FMU paper loop (dnn-rise) from one SSP file,
     with ``rise_cbf.harness.engines.dispatch.run_ssp``: fmpy Gauss-Seidel, fmpy Jacobi and libcosim;
(c)  with ``--full``: the whole dnn-rise paper case, 50 s at h = 1e-4: wall time and
     real-time factor.

Then (unless ``--no-profile``) a cProfile of each of (a) in process, (a) through the
FMU and (b) fmpy, with the cost per component, is written to ``bench/profile_*.txt``.

The inputs of (a) are replayed from a recorded pure-numpy closed loop (filter + nominal
tracker + explicit Euler plant) that reaches the boundary of the safe square, so that
the QP is actually solved in the timed window. See ``bench/README.md``.

Usage::

    python bench/bench_step.py [--steps N] [--full] [--out FILE.json]
"""
from __future__ import annotations

import argparse
import gc
import json
import math
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Callable, Optional, Sequence

import numpy as np

# the script must run from a checkout without installing the project
_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(_ROOT))  # the checkout, for bench.checkout
from bench.checkout import use_checkout  # noqa: E402

use_checkout(_ROOT)  # this checkout, installed or not

from rise_cbf import rise_cbf_filter  # noqa: E402
from rise_cbf.rise_cbf_filter import FilterConfig  # noqa: E402
from rise_cbf.scenarios.paper_filter import build_paper_filter  # noqa: E402
from rise_cbf.plants.models.paper_example import euler_step, nominal_tracker  # noqa: E402

#: Communication / sample step of the paper (s).
STEP = 1e-4
#: The controller parameters of the dnn-rise case (the paper's values otherwise).
CONTROLLER_PARAMETERS = {"mode": "rise", "secondary_model": True, "beta": 1.5}
#: Inputs of the controller FMU, in the order of the replayed array columns.
CONTROLLER_INPUTS = ("x[1]", "x[2]", "u_nom[1]", "u_nom[2]")
#: The master calls the co-simulation's progress callback every this many steps (its default).
PROGRESS_EVERY = 2000
#: Largest |u_fmu - u_inproc| accepted before the benchmark declares a mismatch.
AGREEMENT_TOL = 1e-12


class BenchmarkError(RuntimeError):
    """The benchmark could not measure what it claims to measure (e.g. results disagree)."""


# --------------------------------------------------------------------------- inputs


@dataclass
class Trajectory:
    """A recorded closed loop: the inputs to replay and what the filter answered.

    Attributes
    ----------
    t : list of float
        Sample times t_k (python floats, so that no loop converts them): the master's
        ``time_grid`` (t_k = k h ns / 1e9, as both engines compute them).
    h : list of float
        Step sizes h_k = t_{k+1} - t_k handed to the filter (and the FMU), as the master does.
    x : ndarray, shape (N, 2)
        Measured state x_k.
    u_nom : ndarray, shape (N, 2)
        Nominal input kappa_nom(t_k, x_k).
    u : ndarray, shape (N, 2)
        Safe input the filter returned in the closed loop.
    n_active : ndarray, shape (N,)
        Active QP rows at u_k.
    qp_solved : ndarray of bool, shape (N,)
        True where u_nom violated a barrier row, i.e. OSQP was called (u_k != u_nom_k).
    wall_s : float
        Wall time of the generation.
    """

    t: list
    h: list
    x: np.ndarray
    u_nom: np.ndarray
    u: np.ndarray
    n_active: np.ndarray
    qp_solved: np.ndarray
    wall_s: float

    @property
    def n(self) -> int:
        """Number of recorded steps."""
        return len(self.t)


def make_filter():
    """The in-process filter of the dnn-rise case (same parameters as the FMU's)."""
    return build_paper_filter(FilterConfig(beta=CONTROLLER_PARAMETERS["beta"], mode=CONTROLLER_PARAMETERS["mode"]),
                              secondary_model=CONTROLLER_PARAMETERS["secondary_model"])


def record_closed_loop(sim_time: float, h: float = STEP, input_delay: bool = False) -> Trajectory:
    """Run the pure-numpy filtered closed loop and record its inputs and outputs.

    x_{k+1} = x_k + h (f_k(x_k) + u_k), u_k = filter(t_k, x_k, u_nom_k), u_nom_k from
    :func:`rise_cbf.plants.models.paper_example.nominal_tracker`, x_0 = 0: the paper's Euler loop.

    Parameters
    ----------
    sim_time : float
        Simulated time (s); the state reaches the square's boundary after ~10.3 s.
    h : float
        Step (s).
    input_delay : bool
        Apply the previous step's input instead, x_{k+1} = x_k + h (f_k(x_k) + u_{k-1})
        with u_{-1} = 0 (only to check what the co-simulation master computes).

    Returns
    -------
    Trajectory
    """
    n = int(round(sim_time / h))
    filt = make_filter()
    from rise_cbf.harness.engines.master import time_grid

    grid = time_grid(0.0, h, n)
    t, hs = grid[:n].tolist(), np.diff(grid).tolist()
    xs, u_noms, us = np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2))
    n_active = np.empty(n, dtype=np.int32)
    solved = np.empty(n, dtype=bool)
    x = np.zeros(2)
    u_applied = np.zeros(2)
    wall0 = time.perf_counter()
    for k in range(n):
        u_nom = nominal_tracker(t[k], x)
        s = filt.step(t[k], x, u_nom, hs[k])
        xs[k], u_noms[k], us[k] = x, u_nom, s.u
        n_active[k] = s.n_active
        solved[k] = s.du_norm > 0.0
        if not input_delay:
            u_applied = s.u
        x = euler_step(x, u_applied, hs[k])
        u_applied = s.u
    return Trajectory(t, hs, xs, u_noms, us, n_active, solved, time.perf_counter() - wall0)


# --------------------------------------------------------------------------- replays


@dataclass
class Replay:
    """One way of running the filter over the recorded inputs, timed block by block.

    Attributes
    ----------
    key, label : str
    run : callable
        ``run(k0, k1)`` replays steps k0 .. k1 - 1 (in order, each exactly once).
    u : ndarray, shape (N, 2)
        The safe input each step returned.
    status : ndarray, shape (N, 2)
        (qp_status, n_active) of each step (the FMU's first two Integer outputs).
    block_us : list of float
        us/step of every block of the timed (constrained) window.
    free_block_us : list of float
        us/step of every block of the prefix in which the QP was never solved.
    """

    key: str
    label: str
    run: Callable[[int, int], None]
    u: np.ndarray
    status: np.ndarray
    block_us: list = field(default_factory=list)
    free_block_us: list = field(default_factory=list)


def inprocess_replay(traj: Trajectory, h: float) -> Replay:
    """(a): ``SafetyFilter.step`` in process."""
    filt = make_filter()
    step = filt.step
    t, hs, x, u_nom = traj.t, traj.h, traj.x, traj.u_nom
    u_out = np.zeros((traj.n, 2))
    st_out = np.zeros((traj.n, 2), dtype=np.int32)

    def run(k0: int, k1: int) -> None:
        for k in range(k0, k1):
            s = step(t[k], x[k], u_nom[k], hs[k])
            u_out[k] = s.u
            st_out[k] = (s.status, s.n_active)

    return Replay("a", "(a) in-process SafetyFilter.step", run, u_out, st_out)


def make_core(folder: Path):
    """An initialized ``ControllerCore`` of the paper's description with the dnn-rise
    parameters: the FMU's own step without FMI (``folder`` receives the description)."""
    import shutil

    from rise_cbf.rise_cbf_fmu.controller_core import DESCRIPTION_FILE, ControllerCore

    folder.mkdir(parents=True, exist_ok=True)
    shutil.copy(_ROOT / "scenarios" / "descriptions" / "paper.py", folder / DESCRIPTION_FILE)
    core = ControllerCore(folder)
    for key, value in CONTROLLER_PARAMETERS.items():
        (core.params if key in core.params else core.gains)[key] = value
    core.initialize()
    return core


def core_replay(core, traj: Trajectory, h: float) -> Replay:
    """(a'): ``ControllerCore.step`` in process: the description's filter plus the FMU's
    bookkeeping (inputs and outputs in the core's arrays), no FMI call."""
    x_in, u_nom_in, u, step = core.x, core.u_nom, core.u, core.step
    ints = core.integers
    t, hs, x, u_nom = traj.t, traj.h, traj.x, traj.u_nom
    u_out = np.zeros((traj.n, 2))
    st_out = np.zeros((traj.n, 2), dtype=np.int32)

    def run(k0: int, k1: int) -> None:
        for k in range(k0, k1):
            x_in[:] = x[k]
            u_nom_in[:] = u_nom[k]
            step(t[k], hs[k])
            u_out[k] = u
            st_out[k] = (ints["qp_status"], ints["n_active"])

    return Replay("a_core", "(a') in-process ControllerCore.step", run, u_out, st_out)


def fmu_port_replay(inst, traj: Trajectory, h: float) -> Replay:
    """(b): controller FMU, harness raw ports (one C call per set/get) + ``do_step``."""
    from rise_cbf.harness.runs.controller_outputs import CONTROLLER_INTEGERS, CONTROLLER_REALS

    if CONTROLLER_REALS[:2] != ("u[1]", "u[2]"):
        raise BenchmarkError(f"CONTROLLER_REALS starts with {CONTROLLER_REALS[:2]}, expected u[1], u[2]")
    inp = inst.real_port(list(CONTROLLER_INPUTS))
    out = inst.real_port(list(CONTROLLER_REALS))
    if CONTROLLER_INTEGERS[:2] != ("qp_status", "n_active"):
        raise BenchmarkError(f"CONTROLLER_INTEGERS starts with {CONTROLLER_INTEGERS[:2]}, expected qp_status, n_active")
    ints = inst.integer_port(list(CONTROLLER_INTEGERS))  # the loop reads every Integer output, as the master does
    in_vals, out_vals, int_vals = inp.values, out.values, ints.values[:2]
    t, hs, z = traj.t, traj.h, np.ascontiguousarray(np.hstack([traj.x, traj.u_nom]))
    do_step = inst.do_step
    u_out = np.zeros((traj.n, 2))
    st_out = np.zeros((traj.n, 2), dtype=np.int32)

    def run(k0: int, k1: int) -> None:
        for k in range(k0, k1):
            tk = t[k]
            in_vals[:] = z[k]
            inp.set(tk)
            do_step(tk, hs[k])
            out.get(tk)
            ints.get(tk)
            u_out[k] = out_vals[:2]
            st_out[k] = int_vals

    return Replay("b", "(b) FMU, raw ports (RealPort/IntegerPort)", run, u_out, st_out)


def fmu_wrapper_replay(inst, traj: Trajectory, h: float) -> Replay:
    """(b'): controller FMU through fmpy's ``FMU2Slave`` wrapper methods."""
    from rise_cbf.harness.runs.controller_outputs import CONTROLLER_INTEGERS, CONTROLLER_REALS

    fmu = inst.fmu
    vr_in = [inst.variable(n).valueReference for n in CONTROLLER_INPUTS]
    vr_out = [inst.variable(n).valueReference for n in CONTROLLER_REALS]
    vr_int = [inst.variable(n).valueReference for n in CONTROLLER_INTEGERS]
    set_real, get_real, get_integer, do_step = fmu.setReal, fmu.getReal, fmu.getInteger, fmu.doStep
    t, hs, z = traj.t, traj.h, np.hstack([traj.x, traj.u_nom])
    u_out = np.zeros((traj.n, 2))
    st_out = np.zeros((traj.n, 2), dtype=np.int32)

    def run(k0: int, k1: int) -> None:
        for k in range(k0, k1):
            set_real(vr_in, z[k])
            do_step(t[k], hs[k])
            y = get_real(vr_out)
            q = get_integer(vr_int)
            u_out[k] = y[:2]
            st_out[k] = q[:2]

    return Replay("b_prime", "(b') FMU, fmpy FMU2Slave.setReal/getReal/doStep", run, u_out, st_out)


def blocks_of(k0: int, k1: int, size: int) -> list:
    """[(a, b), ...] covering k0 .. k1 - 1 in chunks of ``size`` (the last may be shorter)."""
    return [(a, min(a + size, k1)) for a in range(k0, k1, size)]


def time_replays(replays: Sequence[Replay], traj: Trajectory, timed_steps: int, n_blocks: int,
                 log: Callable[[str], None]) -> dict:
    """Replay the whole trajectory with every variant, in lockstep, timing each block.

    The variants advance block by block (the order rotating from block to block), so
    a load change on the machine hits all of them alike. The last ``timed_steps``
    steps (where the QP is solved) are the timed window, split into ``n_blocks``
    blocks; the prefix is replayed in blocks of the same size, and the prefix blocks in
    which the QP was never solved give the "free" (nominal-feasible) figure.

    Returns
    -------
    dict
        Facts about the windows (step ranges, QP fractions).
    """
    n = traj.n
    size = timed_steps // n_blocks
    window0 = n - size * n_blocks
    prefix = blocks_of(0, window0, size)
    window = blocks_of(window0, n, size)
    schedule = [(a, b, False) for a, b in prefix] + [(a, b, True) for a, b in window]
    perf = time.perf_counter
    for j, (a, b, timed) in enumerate(schedule):
        free = not timed and not traj.qp_solved[a:b].any()
        r = j % len(replays)
        for rep in list(replays[r:]) + list(replays[:r]):
            gc.collect()
            t0 = perf()
            rep.run(a, b)
            us = (perf() - t0) / (b - a) * 1e6
            if timed:
                rep.block_us.append(us)
            elif free:
                rep.free_block_us.append(us)
        if timed:
            log(f"  block {j + 1}/{len(schedule)} (t = {traj.t[a]:.2f} .. {(b * STEP):.2f} s, timed): "
                + ", ".join(f"{rep.key} {rep.block_us[-1]:.1f}" for rep in replays) + " us/step")
        elif j % 5 == 0:
            log(f"  block {j + 1}/{len(schedule)} (t = {traj.t[a]:.2f} s, prefix{', QP-free' if free else ''})")
    free_steps = sum(b - a for a, b in prefix if not traj.qp_solved[a:b].any())
    return {
        "block_steps": size,
        "timed_window": {"first_step": window0, "steps": n - window0, "blocks": len(window),
                         "t_start": traj.t[window0], "t_stop": n * STEP,
                         "qp_solved_fraction": float(traj.qp_solved[window0:].mean()),
                         "active_fraction": float((traj.n_active[window0:] > 0).mean())},
        "free_prefix": {"steps": free_steps, "blocks": sum(1 for a, b in prefix if not traj.qp_solved[a:b].any())},
    }


# --------------------------------------------------------------------------- co-simulation


def paper_spec(fmus: dict, stop_time: float):
    """The dnn-rise preset of the ``paper`` scenario as a system (tracker, controller, plant)."""
    from rise_cbf.scenarios.library import SCENARIOS

    from rise_cbf.harness.runs.scenario_run import RunOptions, coupled_system

    return coupled_system(SCENARIOS["paper"], fmus, RunOptions(preset="dnn-rise", stop_time=stop_time, step=STEP))


def run_paper(fmus: dict, stop_time: float, progress: Optional[Callable[[int, int], None]] = None):
    """Run :func:`paper_spec` with fmpy (Gauss-Seidel); the Record."""
    from rise_cbf.harness.engines.dispatch import run_spec

    return run_spec(paper_spec(fmus, stop_time), "fmpy", None, progress)[0]


class BlockClock:
    """:func:`run_paper` progress callback that timestamps every PROGRESS_EVERY steps."""

    def __init__(self):
        self.stamps = []

    def __call__(self, k: int, n: int) -> None:
        """Record (k, perf_counter()) for the progress call after step k."""
        self.stamps.append((k, time.perf_counter()))

    def blocks(self) -> list:
        """[(k0, k1, us_per_step), ...] for the full blocks between the loop's callbacks.

        The master calls back after step k when k % PROGRESS_EVERY == 0, and once more
        after the loop; that last interval includes post-loop work and is dropped.
        """
        out = []
        for (k0, t0), (k1, t1) in zip(self.stamps[:-2], self.stamps[1:-1]):
            if k1 > k0:
                out.append((k0 + 1, k1 + 1, (t1 - t0) / (k1 - k0) * 1e6))
        return out


def run_cosim(fmus: dict, stop_time: float, traj: Optional[Trajectory],
              traj_delayed: Optional[Trajectory] = None) -> dict:
    """Run the dnn-rise case through :func:`run_paper` and time it.

    Parameters
    ----------
    fmus : dict
        {"plant": path, "tracker": path, "controller": path}.
    stop_time : float
    traj : Trajectory, optional
        The numpy closed loop, to compare the co-simulated x and u with.
    traj_delayed : Trajectory, optional
        The same loop with a one-step input delay, compared likewise.

    Returns
    -------
    dict
        wall times, us/step (whole loop and median over blocks, split by whether the
        block contained QP solves) and the agreement with the numpy loop.
    """
    clock = BlockClock()
    wall0 = time.perf_counter()
    record = run_paper(fmus, stop_time, progress=clock)
    wall_total = time.perf_counter() - wall0
    if not record.completed:
        raise BenchmarkError(f"co-simulation stopped early: {record.error}")
    n = len(record.t)
    du = record.column("controller.du_norm")
    blocks = clock.blocks()
    qp_blocks = [us for a, b, us in blocks if np.any(du[a:b] > 0.0)]
    free_blocks = [us for a, b, us in blocks if not np.any(du[a:b] > 0.0)]
    res = {
        "stop_time": stop_time, "steps": n,
        "wall_loop_s": record.wall_s, "wall_total_s": wall_total,
        "us_per_step_loop": record.wall_s / n * 1e6,
        "us_per_step_median_block": float(np.median([b[2] for b in blocks])) if blocks else math.nan,
        "block_steps": PROGRESS_EVERY, "blocks": len(blocks),
        "us_per_step_qp_blocks": float(np.median(qp_blocks)) if qp_blocks else None,
        "n_qp_blocks": len(qp_blocks),
        "us_per_step_free_blocks": float(np.median(free_blocks)) if free_blocks else None,
        "n_free_blocks": len(free_blocks),
        "qp_solved_fraction": float(np.mean(du > 0.0)),
        "real_time_factor": stop_time / record.wall_s,
        "real_time_factor_incl_setup": stop_time / wall_total,
    }
    x_cs = record.columns_like("plant.x", 2)
    u_cs = record.columns_like("controller.u", 2)
    for key, ref in (("vs_numpy_loop", traj), ("vs_numpy_loop_input_delay", traj_delayed)):
        if ref is not None:
            m = min(n, ref.n)
            res[key] = {"steps_compared": m, "max_abs_dx": float(np.max(np.abs(x_cs[:m] - ref.x[:m]))),
                        "max_abs_du": float(np.max(np.abs(u_cs[:m] - ref.u[:m])))}
    return res


# --------------------------------------------------------------------------- engines

#: The engine variants of (b): (key, tool, coupling, label).
ENGINES = (("fmpy_gs", "fmpy", "gauss-seidel", "(b) fmpy master, Gauss-Seidel"),
           ("fmpy_jacobi", "fmpy", "jacobi", "(b) fmpy master, Jacobi"),
           ("libcosim", "libcosim", "jacobi", "(b) libcosim (Jacobi)"))


def run_engines(fmus: dict, stop_time: float, rounds: int, log: Callable[[str], None]) -> dict:
    """(b): the dnn-rise system written once as SSP, run by each engine ``rounds`` times.

    The engines run one after the other, the order rotating from round to round; each
    figure is the median over the rounds of ``Record.wall_s / steps`` (the stepping loop
    with its recording; loading and instantiation excluded). libcosim's run and the fmpy
    Jacobi run must give the same record, bit for bit (the engines' cross-check).
    """
    from rise_cbf.harness.engines.dispatch import run_ssp
    from rise_cbf.harness.ssp.writer import write_ssp

    out = {key: {"label": label, "tool": tool, "coupling": coupling, "us_per_step": [], "wall_s": []}
           for key, tool, coupling, label in ENGINES}
    with tempfile.TemporaryDirectory(prefix="bench_ssp_") as tmp:
        path = write_ssp(paper_spec(fmus, stop_time),
                         Path(tmp) / "paper-dnn-rise.ssp")
        records = {}
        for j in range(rounds):
            order = ENGINES[j % len(ENGINES):] + ENGINES[:j % len(ENGINES)]
            for key, tool, coupling, _ in order:
                gc.collect()
                record, _ = run_ssp(path, tool=tool, coupling=coupling)
                if not record.completed:
                    raise BenchmarkError(f"{key}: the co-simulation stopped early: {record.error}")
                n = len(record.t)
                out[key]["us_per_step"].append(record.wall_s / n * 1e6)
                out[key]["wall_s"].append(record.wall_s)
                out[key]["steps"] = n
                records[key] = record
            log(f"  round {j + 1}/{rounds}: " + ", ".join(f"{k} {v['us_per_step'][-1]:.0f}" for k, v in out.items())
                + " us/step")
    for v in out.values():
        v["median_us_per_step"] = float(np.median(v["us_per_step"]))
        v["real_time_factor"] = stop_time / float(np.median(v["wall_s"]))
    a, b = records["fmpy_jacobi"], records["libcosim"]
    same = a.columns == b.columns and a.data.shape == b.data.shape and np.array_equal(
        a.data.view(np.uint64), b.data.view(np.uint64))
    return {"stop_time": stop_time, "rounds": rounds, "engines": out, "jacobi_records_bit_identical": bool(same),
            "qp_solved_fraction": float(np.mean(records["fmpy_gs"].column("controller.du_norm") > 0.0))}


# --------------------------------------------------------------------------- profiles

#: How each profile's functions are grouped into components: (component, matcher) in
#: order, the first match wins; a matcher is (file name part, function name or None).
COMPONENTS = {
    "inprocess": (
        ("QP (SafetyQP, OSQP)", (("rise_cbf_filter/qp.py", None), ("~", "osqp"))),
        ("secondary model (MLP)", (("secondary_model.py", None),)),
        ("observer", (("observer.py", None),)),
        ("description callbacks (system.py, the description)", (("rise_cbf_filter/system.py", None),
                                                                 ("system_description.py", None),
                                                                 ("descriptions/paper.py", None),
                                                                 ("rise_cbf_filter/barrier.py", None))),
        ("SafetyFilter.step (the rest)", (("safety_filter.py", None), ("bounds.py", None))),
        ("controller core (FMU bookkeeping)", (("controller_core.py", None),)),
        ("benchmark loop", (("bench_step.py", None),)),
    ),
}
COMPONENTS["fmu"] = COMPONENTS["inprocess"][:-1] + (
    ("pythonfmu facade (get/set/do_step in Python)", (("controller_facade.py", None), ("fmi2_controller.py", None),
                                                      ("fmi2slave.py", None))),
    ("FMI layer: ctypes + pythonfmu C++ (time in the port and do_step wrappers)", (("fmi2_instance.py", None),
                                                                                  ("harness/fmi/ports.py", None))),
    ("benchmark loop", (("bench_step.py", None),)),
)
COMPONENTS["cosim"] = COMPONENTS["fmu"][:-1] + (
    ("plant + tracker FMUs (Python)", (("plants/", None),)),
    ("master loop (CoSimulation.run itself, numpy take and copies)", (("harness/engines/master.py", None), ("~", "take"))),
)


#: Label of the functions no component matches (numpy's Python wrappers, builtins).
OTHER = "other (numpy, builtins, ...)"


def _component_of(func, groups) -> str:
    filename, _, name = func
    for label, matchers in groups:
        for part, fname in matchers:
            if part == "~":
                if fname in name:
                    return label
            elif part in filename and (fname is None or fname == name):
                return label
    return OTHER


def profile_summary(stats, groups, steps: int) -> list:
    """[(component, us/step own, us/step with its numpy/builtin callees, share), ...].

    Own time (tottime) of the functions of each component; a C call the profiler sees
    as a function of its own (a numpy function, a builtin) is charged, in the second
    figure, to the component of the Python function that called it (through numpy's
    own Python wrappers, up to 6 levels), in proportion to the time of each call edge.
    What no component calls (or the profiler cannot trace) stays "other". The share is
    that of the second figure. A ufunc applied by an operator (``a @ b``, ``a + b``) is
    not a function call for the profiler: it is in the own time of the caller.
    """
    data = stats.stats
    own, total_with = {}, {}
    for func, (cc, nc, tt, ct, callers) in data.items():
        key = _component_of(func, groups)
        own[key] = own.get(key, 0.0) + tt

    def charge(func, amount, depth):
        key = _component_of(func, groups)
        if key != OTHER or depth >= 6 or func not in data:
            total_with[key] = total_with.get(key, 0.0) + amount
            return
        callers = data[func][4]
        edge = {c: v[2] for c, v in callers.items()}  # the callee's own time under each caller
        weight = sum(edge.values())
        if not callers or weight <= 0.0:
            total_with[key] = total_with.get(key, 0.0) + amount
            return
        for caller, w in edge.items():
            charge(caller, amount * w / weight, depth + 1)

    for func, (cc, nc, tt, ct, callers) in data.items():
        if _component_of(func, groups) == OTHER:
            charge(func, tt, 0)
        else:
            key = _component_of(func, groups)
            total_with[key] = total_with.get(key, 0.0) + tt
    total = sum(total_with.values())
    keys = set(own) | set(total_with)
    return sorted(((k, own.get(k, 0.0) / steps * 1e6, total_with.get(k, 0.0) / steps * 1e6,
                    total_with.get(k, 0.0) / total) for k in keys), key=lambda e: -e[2])


def write_profile(path: Path, title: str, profiler, groups, steps: int, wall_us: Optional[float],
                  note: str = "") -> dict:
    """Write the component summary and the top entries of one cProfile run to ``path``."""
    import io
    import pstats

    stats = pstats.Stats(profiler)
    summary = profile_summary(stats, groups, steps)
    buf = io.StringIO()
    buf.write(f"{title}\n{'=' * len(title)}\n\n")
    buf.write(f"{steps} steps under cProfile (the profiler inflates Python-level work: use the shares, and the\n"
              f"timed figures of bench_step.py for the absolute cost"
              + (f"; unprofiled: {wall_us:.1f} us/step" if wall_us else "") + ").\n")
    if note:
        buf.write(note.rstrip() + "\n")
    buf.write("\ntime per component, us/step under the profiler: own time, and with the numpy/builtin calls it\n"
              "makes (share of the profiled total)\n\n")
    buf.write(f"  {'own':>8s}  {'with calls':>10s}  {'share':>6s}  component\n")
    for label, us_own, us, share in summary:
        buf.write(f"  {us_own:8.1f}  {us:10.1f}  {100 * share:5.1f}%  {label}\n")
    for key, heading in (("tottime", "own time"), ("cumulative", "cumulative time")):
        buf.write(f"\ntop 30 functions by {heading}\n\n")
        out = io.StringIO()
        pstats.Stats(profiler, stream=out).strip_dirs().sort_stats(key).print_stats(30)
        text = out.getvalue()
        buf.write(text[text.index("   ncalls"):] if "   ncalls" in text else text)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(buf.getvalue())
    return {"file": str(path), "steps": steps,
            "components": [{"component": k, "own_us_per_step": o, "us_per_step": us, "share": sh}
                           for k, o, us, sh in summary]}


def run_profiles(replays: dict, traj: Trajectory, fmus: dict, out_dir: Path, steps: int, cosim_time: float,
                 log: Callable[[str], None]) -> dict:
    """cProfile of (a) in process, (a) through the FMU (fresh replays over the last
    ``steps`` steps of the trajectory, the QP-active window) and (b) fmpy over
    ``cosim_time`` (a fresh run of the co-simulation)."""
    import cProfile

    res = {}
    n = traj.n
    k0 = max(0, n - steps)
    for key, kind, title in (("a", "inprocess", "(a) controller step in process: SafetyFilter.step"),
                             ("b", "fmu", "(a) controller step through the FMU (fmpy loop, raw ports)")):
        rep = replays[key]
        prefix = rep.run_fresh  # a new replay object whose state reached step k0
        run = prefix(k0)
        prof = cProfile.Profile()
        prof.enable()
        run(k0, n)
        prof.disable()
        qp = float(traj.qp_solved[k0:].mean())
        res[key] = write_profile(out_dir / f"profile_{kind}.txt", title, prof, COMPONENTS[kind], n - k0,
                                 rep.window_median,
                                 note=f"steps t = {traj.t[k0]:.2f} .. {n * STEP:.2f} s of the dnn-rise loop; "
                                      f"OSQP called in {100 * qp:.0f}% of them.")
        log(f"  wrote {res[key]['file']}")
    prof = cProfile.Profile()

    def progress(k: int, n: int) -> None:  # the stepping loop only: on at its start, off at its end
        if k == 0:
            prof.enable()
        elif k >= n:
            prof.disable()

    record = run_paper(fmus, cosim_time, progress=progress)
    steps_c = len(record.t)
    res["cosim"] = write_profile(out_dir / "profile_cosim.txt",
                                 "(b) one co-simulation step, fmpy Gauss-Seidel, 3 FMUs (dnn-rise)", prof,
                                 COMPONENTS["cosim"], steps_c, None,
                                 note=f"run_paper over {cosim_time:g} s ({steps_c} steps; OSQP called in "
                                      f"{100 * float(np.mean(record.column('controller.du_norm') > 0)):.0f}% of "
                                      "them); the stepping loop only (profiler on from the master's first progress "
                                      "call to its last).")
    log(f"  wrote {res['cosim']['file']}")
    return res


# --------------------------------------------------------------------------- report


def summary_stats(values: Sequence[float]) -> dict:
    """median / min / max of per-block us/step."""
    if not values:
        return {"median": None, "min": None, "max": None, "n_blocks": 0}
    v = np.asarray(values, dtype=float)
    return {"median": float(np.median(v)), "min": float(v.min()), "max": float(v.max()), "n_blocks": int(v.size)}


def fmt(v: Optional[float], spec: str = ".1f") -> str:
    """``format(v, spec)``, or "-" for a missing value."""
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


#: Targets of the issue (2-core machine): FMU step / in-process step, and the 50 s case.
TARGET_FMU_RATIO = 1.5
TARGET_FULL_WALL_S = 60.0


def print_table(results: dict) -> None:
    """The human-readable summary of ``results`` (also what the JSON holds)."""
    rep, tw = results["replay"], results["replay"]["windows"]["timed_window"]
    base = rep["a"]["window"]["median"]
    base_free = rep["a"]["free"]["median"]
    print()
    print(f"(a) controller step, h = {STEP:g} s, median us/step over blocks of {rep['windows']['block_steps']} "
          f"steps (min..max in brackets)")
    print(f"timed window: t = {tw['t_start']:.2f} .. {tw['t_stop']:.2f} s, {tw['blocks']} blocks, "
          f"QP solved in {100 * tw['qp_solved_fraction']:.0f}% of the steps; "
          f"'free' = prefix blocks with no QP solve ({rep['windows']['free_prefix']['blocks']} blocks)")
    print()
    head = f"{'figure':54s} {'us/step':>8s} {'[min..max]':>17s} {'ratio/(a)':>9s} {'free':>7s} {'ratio':>6s}"
    print(head)
    print("-" * len(head))
    for key in ("a", "a_core", "b", "b_prime"):
        r = rep[key]
        w, f = r["window"], r["free"]
        print(f"{r['label']:54s} {fmt(w['median']):>8s} {'[' + fmt(w['min']) + '..' + fmt(w['max']) + ']':>17s} "
              f"{fmt(w['median'] / base, '.2f'):>9s} {fmt(f['median']):>7s} "
              f"{fmt(f['median'] / base_free if f['median'] and base_free else None, '.2f'):>6s}")
    print()
    ratios = results["ratios"]
    print(f"FMU overhead: (b)/(a) = {ratios['b/a']:.2f} (QP window), {fmt(ratios.get('b_free/a_free'), '.2f')} "
          f"(QP-free); (b)/(a') = {ratios['b/a_core']:.2f}, {fmt(ratios.get('b_free/a_core_free'), '.2f')}; "
          f"target <= {TARGET_FMU_RATIO:g}: {'met' if ratios['b/a'] <= TARGET_FMU_RATIO else 'NOT met'} "
          f"(window), {'met' if (ratios.get('b_free/a_free') or 9) <= TARGET_FMU_RATIO else 'NOT met'} (QP-free)")
    ag = results["agreement"]
    print(f"agreement over all {ag['steps']} replayed steps: max |u - u_(a)| = {ag['max_abs_du_a_core']:.3g} (a'), "
          f"{ag['max_abs_du_b']:.3g} (b), {ag['max_abs_du_b_prime']:.3g} (b'); max |u_(a) - u_closed_loop| = "
          f"{ag['max_abs_du_a_vs_loop']:.3g}; qp_status/n_active mismatches: {ag['status_mismatches_a_core']} (a'), "
          f"{ag['status_mismatches_b']} (b), {ag['status_mismatches_b_prime']} (b')")
    e = results.get("engines")
    if e:
        print()
        print(f"(b) one co-simulation step, 3 FMUs (dnn-rise, {e['stop_time']:g} s from one SSP, QP solved in "
              f"{100 * e['qp_solved_fraction']:.0f}% of the steps), median of {e['rounds']} rounds:")
        gs = e["engines"]["fmpy_gs"]["median_us_per_step"]
        for key, v in e["engines"].items():
            print(f"    {v['label']:36s} {v['median_us_per_step']:7.1f} us/step  {v['median_us_per_step'] / gs:5.2f} x "
                  f"fmpy GS   real-time factor {v['real_time_factor']:.3f}   "
                  f"[{', '.join(f'{x:.0f}' for x in v['us_per_step'])}]")
        print(f"    fmpy Jacobi and libcosim records bit-identical: {e['jacobi_records_bit_identical']}")
    c = results.get("cosim")
    if c:
        vs, vd = c.get("vs_numpy_loop"), c.get("vs_numpy_loop_input_delay")
        print(f"    fmpy GS (run_paper, {c['stop_time']:g} s): {c['us_per_step_loop']:.1f} us/step loop, median "
              f"over blocks {fmt(c['us_per_step_median_block'])}; vs numpy loop x+ = x + h(f(x) + u_k) over "
              f"{vs['steps_compared']} steps: max |dx| = {vs['max_abs_dx']:.3g}, max |du| = {vs['max_abs_du']:.3g}"
              + (f"; with u_(k-1): max |dx| = {vd['max_abs_dx']:.3g}" if vd else ""))
    d = results.get("full")
    if d:
        print()
        print(f"(c) full paper case dnn-rise, {d['stop_time']:g} s at h = {STEP:g} s ({d['steps']} steps):")
        print(f"    wall {d['wall_loop_s']:.1f} s loop ({d['wall_total_s']:.1f} s incl. SSP and instantiation), "
              f"{d['us_per_step_loop']:.1f} us/step, real-time factor {d['real_time_factor']:.4f} "
              f"({d['real_time_factor_incl_setup']:.4f} incl. setup); target <= {TARGET_FULL_WALL_S:g} s: "
              f"{'met' if d['wall_total_s'] <= TARGET_FULL_WALL_S else 'NOT met'}")
        print(f"    median over blocks of {d['block_steps']} steps: {fmt(d['us_per_step_median_block'])} us/step; "
              f"blocks with QP solves {fmt(d['us_per_step_qp_blocks'])} ({d['n_qp_blocks']}), "
              f"QP-free blocks {fmt(d['us_per_step_free_blocks'])} ({d['n_free_blocks']}); "
              f"QP solved in {100 * d['qp_solved_fraction']:.0f}% of the steps")
        vs = d.get("vs_numpy_loop")
        if vs:
            print(f"    vs numpy loop x+ = x + h(f(x) + u_k) over {vs['steps_compared']} steps: "
                  f"max |dx| = {vs['max_abs_dx']:.3g}, max |du| = {vs['max_abs_du']:.3g}")
    prof = results.get("profiles")
    if prof:
        print()
        for key, p in prof.items():
            top = ", ".join(f"{c['component'].split(' (')[0]} {100 * c['share']:.0f}%" for c in p["components"][:4])
            print(f"profile {Path(p['file']).name}: {top}")
    env = results["environment"]
    print()
    print(f"peak RSS {env['peak_rss_mib']:.0f} MiB; load average {env['loadavg_start'][0]:.2f} at start, "
          f"{env['loadavg_end'][0]:.2f} at end; {env['cpu_count']} CPUs; total {results['wall_total_s']:.0f} s")


def git_state() -> dict:
    """HEAD and the modified files of the checkout (other people edit it concurrently)."""
    def git(*cmd):
        try:
            return subprocess.run(["git", "-C", str(_ROOT), *cmd], capture_output=True, text=True, timeout=10,
                                  check=True).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return None
    status = git("status", "--porcelain", "--untracked-files=no")
    return {"head": git("rev-parse", "HEAD"), "modified": status.splitlines() if status else []}


def environment() -> dict:
    """Interpreter, package versions, machine and git state, for the JSON record."""
    versions = {}
    for dist in ("numpy", "scipy", "osqp", "fmpy", "pythonfmu", "libcosimpy"):
        try:
            versions[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            versions[dist] = None
    return {"python": sys.version.split()[0], "platform": platform.platform(), "cpu_count": os.cpu_count(),
            "versions": versions, "rise_cbf_filter": str(Path(rise_cbf_filter.__file__).parent),
            "git": git_state(), "loadavg_start": list(os.getloadavg())}


# --------------------------------------------------------------------------- main


def parse_args(argv: Optional[Sequence[str]] = None) -> argparse.Namespace:
    """Parse and check the command line (errors exit through ``argparse``)."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="Figures are explained in bench/README.md.")
    p.add_argument("--steps", type=int, default=25000,
                   help="timed steps per variant of (a): the last N steps of the replay (default 25000)")
    p.add_argument("--blocks", type=int, default=5, help="blocks the timed window is split into (default 5)")
    p.add_argument("--sim-time", type=float, default=14.0,
                   help="length of the recorded closed loop in s (default 14; the QP becomes active after ~10.3 s)")
    p.add_argument("--cosim-time", type=float, default=2.0,
                   help="simulated time of the co-simulations of (b), s (default 2)")
    p.add_argument("--rounds", type=int, default=2, help="runs per engine in (b) (default 2; the median is shown)")
    p.add_argument("--full", action="store_true", help="also run (c): dnn-rise for 50 s at h = 1e-4 (~1 min)")
    p.add_argument("--full-time", type=float, default=50.0, help=argparse.SUPPRESS)
    p.add_argument("--no-libcosim", action="store_true", help="leave libcosim out of (b)")
    p.add_argument("--no-profile", action="store_true", help="do not write bench/profile_*.txt")
    p.add_argument("--profile-steps", type=int, default=20000,
                   help="steps of each profiled replay of (a) (default 20000, the end of the replay)")
    p.add_argument("--profile-dir", type=Path, default=Path(__file__).resolve().parent,
                   help="where the profile_*.txt files go (default: bench/)")
    p.add_argument("--out", type=Path, default=None, help="write the results as JSON to this file")
    p.add_argument("--quiet", action="store_true", help="print only the final table")
    args = p.parse_args(argv)
    if not (math.isfinite(args.sim_time) and args.sim_time > 0):
        p.error(f"--sim-time: got {args.sim_time}, expected a finite time > 0")
    n = int(round(args.sim_time / STEP))
    if args.blocks < 1:
        p.error(f"--blocks: got {args.blocks}, expected >= 1")
    if args.rounds < 1:
        p.error(f"--rounds: got {args.rounds}, expected >= 1")
    if args.steps < args.blocks:
        p.error(f"--steps: got {args.steps}, expected >= --blocks ({args.blocks})")
    if args.steps > n:
        p.error(f"--steps {args.steps} exceeds the {n} steps of --sim-time {args.sim_time:g}")
    if not 1 <= args.profile_steps <= n:
        p.error(f"--profile-steps: got {args.profile_steps}, expected 1 .. {n}")
    for name in ("cosim_time", "full_time"):
        v = getattr(args, name)
        k = v / STEP
        if not (math.isfinite(v) and v > 0 and abs(k - round(k)) < 1e-6 and round(k) >= 3 * PROGRESS_EVERY):
            p.error(f"--{name.replace('_', '-')}: got {v}, expected a multiple of {STEP:g} s of at least "
                    f"{3 * PROGRESS_EVERY * STEP:g} s")
    return args


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the benchmark; 0 on success, 1 when the FMU and the in-process filter disagree."""
    args = parse_args(argv)
    from rise_cbf.harness.build.paper_fmus import build_all
    from rise_cbf.harness.fmi.fmi2_instance import FmuInstance

    log = (lambda msg: None) if args.quiet else (lambda msg: print(msg, flush=True))
    wall0 = time.perf_counter()
    results = {"step": STEP, "controller_parameters": CONTROLLER_PARAMETERS, "environment": environment(),
               "arguments": {"steps": args.steps, "blocks": args.blocks, "sim_time": args.sim_time,
                             "cosim_time": args.cosim_time, "rounds": args.rounds, "full": args.full}}

    log(f"recording the numpy closed loop for {args.sim_time:g} s ({int(round(args.sim_time / STEP))} steps) ...")
    traj = record_closed_loop(args.sim_time)
    first = int(np.argmax(traj.qp_solved)) if traj.qp_solved.any() else None
    log(f"  {traj.wall_s:.1f} s; max |x_i| = {np.abs(traj.x).max():.4f}; "
        + (f"first QP solve at t = {traj.t[first]:.4f} s" if first is not None else "the QP is never solved"))
    results["trajectory"] = {"steps": traj.n, "wall_s": traj.wall_s, "max_abs_x": float(np.abs(traj.x).max()),
                             "first_qp_solve_t": traj.t[first] if first is not None else None,
                             "qp_solved_fraction": float(traj.qp_solved.mean())}

    with tempfile.TemporaryDirectory(prefix="bench_step_") as tmp:
        log("building the FMUs ...")
        t_build = time.perf_counter()
        fmus = build_all(Path(tmp))  # the paper's controller, generic plant (FMI 2) and tracker
        results["build_s"] = time.perf_counter() - t_build

        log(f"(a) replaying {traj.n} steps with (a), (a'), (b), (b') in lockstep; timed window = last "
            f"{args.steps} steps ...")
        with FmuInstance(fmus["controller"], "controller", CONTROLLER_PARAMETERS) as inst_b, \
                FmuInstance(fmus["controller"], "controller_wrapped", CONTROLLER_PARAMETERS) as inst_bp:
            replays = [inprocess_replay(traj, STEP), core_replay(make_core(Path(tmp) / "core"), traj, STEP),
                       fmu_port_replay(inst_b, traj, STEP), fmu_wrapper_replay(inst_bp, traj, STEP)]
            windows = time_replays(replays, traj, args.steps, args.blocks, log)
            fmu_log_counts = {inst_b.name: dict(inst_b.log.counts), inst_bp.name: dict(inst_bp.log.counts)}
        ra, rc, rb, rbp = replays
        results["replay"] = {"windows": windows, "fmu_log_counts": fmu_log_counts}
        for rep in replays:
            results["replay"][rep.key] = {"label": rep.label, "window": summary_stats(rep.block_us),
                                          "free": summary_stats(rep.free_block_us),
                                          "block_us": rep.block_us}
        rr = results["replay"]
        base, base_free = rr["a"]["window"]["median"], rr["a"]["free"]["median"]
        results["ratios"] = {f"{k}/a": rr[k]["window"]["median"] / base for k in ("a_core", "b", "b_prime")}
        results["ratios"]["b/a_core"] = rr["b"]["window"]["median"] / rr["a_core"]["window"]["median"]
        if base_free and rr["b"]["free"]["median"]:
            results["ratios"]["b_free/a_free"] = rr["b"]["free"]["median"] / base_free
            results["ratios"]["b_free/a_core_free"] = rr["b"]["free"]["median"] / rr["a_core"]["free"]["median"]

        agreement = {
            "steps": traj.n,
            "max_abs_du_a_core": float(np.max(np.abs(rc.u - ra.u))),
            "max_abs_du_b": float(np.max(np.abs(rb.u - ra.u))),
            "max_abs_du_b_prime": float(np.max(np.abs(rbp.u - ra.u))),
            "max_abs_du_a_vs_loop": float(np.max(np.abs(ra.u - traj.u))),
            "status_mismatches_a_core": int(np.count_nonzero(np.any(rc.status != ra.status, axis=1))),
            "status_mismatches_b": int(np.count_nonzero(np.any(rb.status != ra.status, axis=1))),
            "status_mismatches_b_prime": int(np.count_nonzero(np.any(rbp.status != ra.status, axis=1))),
        }
        results["agreement"] = agreement

        log(f"(b) co-simulating dnn-rise for {args.cosim_time:g} s with run_paper (fmpy, blocks) ...")
        delayed = record_closed_loop(args.cosim_time, input_delay=True)
        results["cosim"] = run_cosim(fmus, args.cosim_time, traj, delayed)
        if not args.no_libcosim:
            log(f"(b) the same system from one SSP: fmpy Gauss-Seidel, fmpy Jacobi, libcosim, {args.rounds} rounds ...")
            results["engines"] = run_engines(fmus, args.cosim_time, args.rounds, log)

        if args.full:
            log(f"(c) full paper case dnn-rise, {args.full_time:g} s ...")
            results["full"] = run_cosim(fmus, args.full_time, traj)

        if not args.no_profile:
            log(f"profiling (a) over the last {args.profile_steps} steps and (b) over {args.cosim_time:g} s ...")
            medians = {"a": rr["a"]["window"]["median"], "b": rr["b"]["window"]["median"]}
            with FmuInstance(fmus["controller"], "controller_profiled", CONTROLLER_PARAMETERS) as inst_p:
                fresh = {
                    "a": _Fresh(lambda: inprocess_replay(traj, STEP), medians["a"]),
                    "b": _Fresh(lambda: fmu_port_replay(inst_p, traj, STEP), medians["b"]),
                }
                results["profiles"] = run_profiles(fresh, traj, fmus, args.profile_dir, args.profile_steps,
                                                   args.cosim_time, log)

    env = results["environment"]
    env["loadavg_end"] = list(os.getloadavg())
    env["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux
    results["wall_total_s"] = time.perf_counter() - wall0
    print_table(results)

    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=2, default=float) + "\n")
        print(f"wrote {args.out}")

    worst = max(agreement["max_abs_du_b"], agreement["max_abs_du_b_prime"], agreement["max_abs_du_a_core"])
    mismatches = agreement["status_mismatches_b"] + agreement["status_mismatches_b_prime"] + \
        agreement["status_mismatches_a_core"]
    if worst > AGREEMENT_TOL or mismatches:
        print(f"bench_step: the FMU and the in-process filter disagree (max |du| = {worst:.3g} > {AGREEMENT_TOL:g} "
              f"or qp_status/n_active differ): the figures do not compare the same computation", file=sys.stderr)
        return 1
    if "engines" in results and not results["engines"]["jacobi_records_bit_identical"]:
        print("bench_step: fmpy (Jacobi) and libcosim records differ: the engines do not run the same computation",
              file=sys.stderr)
        return 1
    if not traj.qp_solved[windows["timed_window"]["first_step"]:].any():
        print("bench_step: warning: the QP is never solved in the timed window (raise --sim-time)", file=sys.stderr)
    return 0


class _Fresh:
    """A replay to profile: ``run_fresh(k0)`` builds a new one (a new filter, or a replay
    on a new FMU instance), runs it unprofiled up to step k0 and returns its ``run``.
    ``window_median`` is the unprofiled figure of that replay, for the profile's header."""

    def __init__(self, make: Callable[[], Replay], window_median: Optional[float]):
        self.make, self.window_median = make, window_median

    def run_fresh(self, k0: int) -> Callable[[int, int], None]:
        rep = self.make()
        for a, b in blocks_of(0, k0, 10000):
            rep.run(a, b)
        return rep.run


if __name__ == "__main__":
    sys.exit(main())
