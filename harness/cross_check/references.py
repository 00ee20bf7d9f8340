"""Reference results of our FMUs in the modelica/fmi-cross-check layout, for other tools.

``rise-cbf cross-check --out DIR`` builds every co-simulation FMU the project makes (the
paper's controller, plant and tracker of :func:`rise_cbf.harness.build.paper_fmus.build_all`, and for every
scenario of :data:`rise_cbf.scenarios.library.SCENARIOS` its controller and plant in FMI 2 and
FMI 3, and the native (C) builds of the paper's FMUs: the controller FMI 2 and FMI 3, the
plant and the tracker FMI 2, as ``<identifier>_native``, when casadi and a C compiler are
available) and writes, per FMU, the files of the FMI Cross-Check rules (4.1, "Files to
submit" and "Directory Structure")::

    DIR/fmus/<2.0|3.0>/cs/<platform>/rise-cbf/<version>/<Model>/
        <Model>.fmu       the FMU as built
        <Model>_in.csv    its input signals (only when it has inputs)
        <Model>_ref.csv   every Real and Integer output
        <Model>_ref.opt   StartTime, StopTime, StepSize, RelTol, OutputIntervalLength
        ReadMe.txt        how the reference was made

``<platform>`` is the host's: ``linux64`` for FMI 2, ``x86_64-linux`` for FMI 3 on this
machine (the 4.1 rules predate FMI 3 and list only FMI 1/2 platform names: for FMI 3 the
folder is ``3.0`` and the platform its FMI 3 tuple); ``<version>`` is this package's.
``<Model>`` is the FMU's model identifier, except where two different FMUs share one
(``<Model>_library``); the library's FMI 2 paper controller and plant are the paper's
``RiseCbfController`` and ``PaperPlant`` (same description or model, same FMI version) and
appear once.

The CSV files follow the rules' appendix: comma-separated, first column ``time``, the
variable names double-quoted in the first line and exactly as in ``modelDescription.xml``,
numbers as C floating-point literals (Python's shortest round-trip ``repr``, so every value
is read back bit for bit), integers unquoted, at most 1 MB per file.

How a reference is made
-----------------------
1. **Inputs.** A short closed loop of the FMUs with the harness
   (the ``paper`` scenario's preset ``dnn-rise`` through :func:`rise_cbf.harness.runs.scenario_run.coupled_system`
   and :func:`rise_cbf.harness.engines.dispatch.run_spec`, every FMU at its start values, for the paper's FMUs;
   :func:`rise_cbf.harness.runs.scenario_run.run_scenario` for each scenario and FMI version), N + 1 = 1025
   communication points. A controller's ``_in.csv`` holds what it read (the plant's states, and
   the tracker's ``u_nom`` for the paper controller), a plant's the controller's outputs it read,
   the tracker's the plant's states; row t_k is the value set before ``doStep(t_k, h)``.
2. **Reference.** The FMU as shipped (every parameter at its start value) run by fmpy from
   the files just written: ``fmpy.simulate_fmu(fmu, start_time=0, stop_time=N h, step_size=h,
   output_interval=h, relative_tolerance=RelTol, input=fmpy.util.read_csv(<Model>_in.csv),
   output=[every Real and Integer output])``. ``output_interval = h`` matters: fmpy steps a
   co-simulation FMU at ``output_interval``, not at ``step_size``.
3. **Check.** The reference is compared with the closed loop's own recording of the same FMU
   (:func:`loop_agreement`). Where the loop set parameters away from their start values (the
   library plants run with ``integrator = rk4, substeps = 4`` in the harness, their start
   values are ``euler``), the FMU is run once more with those parameters and that run is
   compared with the loop instead; the difference between the reference and the loop is then
   reported as the effect of the start values (Euler against RK4), not as an error.

Why the step is a power of two
------------------------------
An importer forms the communication points and step sizes itself: fmpy passes
``h_k = t_(k+1) - t_k`` with ``t_k = t0 + k h``, other masters pass a constant ``h`` and add it
up. With a decimal h (5e-4) these differ in the last bit, and the RISE observer's sign term
amplifies that: the time-varying scenario's controller fed the same inputs gave ``d_hat``
values 4e-3 apart between the two conventions over 1000 steps. With ``h = 2^-k`` every
``t_k``, every difference and every running sum is exact, so all importers pass the same
numbers and the reference is reproduced bit for bit (and equals the closed loop bit for bit).
The step is the largest power of two not above the scenario's step, but at least
:data:`MIN_STEP` (the paper's 1e-4 s becomes 2^-11 s), and every reference has
:data:`STEPS` steps, so that the files stay well below the rules' 1 MB.
"""
from __future__ import annotations

import importlib.util
import json
import math
import shutil
import sys
import tempfile
import time
import zipfile
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Callable, Optional, Sequence

import fmpy
import numpy as np
from fmpy import read_model_description
from fmpy.util import read_csv as fmpy_read_csv
from numpy.lib import recfunctions

from rise_cbf.plants.fmu.core import DEFAULT_SUBSTEPS
from rise_cbf.scenarios.library import SCENARIOS

from rise_cbf.harness.build.native_controller import NativeBuildError, build_native_controller, c_compiler
from rise_cbf.harness.build.native_plants import build_native_plant, build_native_tracker
from rise_cbf.harness.build.paper_fmus import PAPER_DESCRIPTION, PAPER_PLANT_REF, build_all
from rise_cbf.harness.engines.dispatch import run_spec
from rise_cbf.harness.runs.scenario_run import RunOptions, build_scenario_fmus, coupled_system, run_scenario

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the version comes from the installed metadata
    tomllib = None

#: Tool name in the layout (``fmus/.../<Tool_Name>/<Tool_Version>/``).
TOOL_NAME = "rise-cbf"

#: The FMI version folders and the FMI type folder of the layout.
FMI_FOLDERS = {2: "2.0", 3: "3.0"}
FMI_TYPE = "cs"

#: Steps per reference (N; the files have N + 1 rows, t = 0 .. N h).
STEPS = 1024

#: Smallest reference step, s (2^-11 = 4.88e-4 s).
MIN_STEP = 2.0 ** -11

#: ``RelTol`` of the ``_ref.opt`` files; passed to ``simulate_fmu`` as the tolerance.
#: Our FMUs are fixed-step and do not use it.
REL_TOL = 1e-6

#: Agreement with the closed loop is required to this tolerance (per sample,
#: ``|y - y_loop| <= LOOP_ATOL + LOOP_RTOL |y_loop|``); bit-for-bit equality is reported apart.
LOOP_RTOL = 1e-9
LOOP_ATOL = 1e-12

#: Largest file the cross-check rules allow (the .fmu excepted), bytes.
MAX_FILE_BYTES = 1_000_000

#: Name of the summary written into the root of the layout.
SUMMARY_NAME = "cross_check_summary.json"

#: FMI types recorded as outputs (numbers only: the CSV rules allow no strings).
NUMERIC_TYPES = ("Real", "Integer", "Float64", "Float32", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32",
                 "Int64", "UInt64")
_INTEGER_KINDS = "iub"

#: Required keys of a ``_ref.opt`` file, in the order written.
OPT_KEYS = ("StartTime", "StopTime", "StepSize", "RelTol")

#: The paper case whose controller parameters are the FMU's start values.
PAPER_LOOP_CASE = "dnn-rise"

#: ``source`` of the paper's three FMUs of :func:`rise_cbf.harness.build.paper_fmus.build_all` (else a scenario name).
PAPER_SOURCE = "paper-fmus"

#: ``source`` of the native (C) builds of the paper's FMUs (issue 14: the controller FMI 2 and
#: FMI 3, :func:`rise_cbf.harness.build.native_controller.build_native_controller`; the plant and the
#: tracker FMI 2, :mod:`rise_cbf.harness.build.native_plants`).
NATIVE_SOURCE = "paper-native-fmus"

#: Suffix of the native models' names in the layout (their model identifiers are the Python
#: FMUs'; the names keep the two apart, as the builders' ``_native.fmu`` file names do).
NATIVE_SUFFIX = "_native"


class CrossCheckError(ValueError):
    """A cross-check file or run is not what it must be (the message says what and why)."""


# --------------------------------------------------------------------------- versions


def tool_version() -> str:
    """This package's version: ``pyproject.toml`` of the source tree, else the installed metadata."""
    pyproject = Path(__file__).resolve().parent.parent / "pyproject.toml"
    if pyproject.is_file() and tomllib is not None:
        with open(pyproject, "rb") as fh:
            project = tomllib.load(fh).get("project", {})
        if project.get("name") == "rise-cbf-fmu" and project.get("version"):
            return str(project["version"])
    try:
        return metadata.version("rise-cbf-fmu")
    except metadata.PackageNotFoundError:
        raise CrossCheckError("tool version: got no pyproject.toml beside the harness and no installed "
                              "'rise-cbf-fmu', expected one of them") from None


def _package_version(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "not installed"


def host_platform(fmi: int) -> str:
    """The layout's platform folder for this host: fmpy's ``platform`` (FMI 2, e.g. ``linux64``)
    or ``platform_tuple`` (FMI 3, e.g. ``x86_64-linux``)."""
    if fmi == 2:
        return fmpy.platform
    if fmi == 3:
        return fmpy.platform_tuple
    raise CrossCheckError(f"fmi: got {fmi!r}, expected 2 or 3")


def reference_step(scenario_step: float) -> float:
    """The reference's communication step for a scenario step: the largest power of two
    not above it, but at least :data:`MIN_STEP` (see the module docstring)."""
    if not (isinstance(scenario_step, (int, float)) and math.isfinite(scenario_step) and scenario_step > 0):
        raise CrossCheckError(f"scenario step: got {scenario_step!r}, expected a finite number > 0")
    return max(2.0 ** math.floor(math.log2(scenario_step)), MIN_STEP)


# --------------------------------------------------------------------------- files


def layout_dir(root: Path, fmi: int, model: str, version: Optional[str] = None,
               platform: Optional[str] = None) -> Path:
    """``root/fmus/<2.0|3.0>/cs/<platform>/rise-cbf/<version>/<model>``."""
    if fmi not in FMI_FOLDERS:
        raise CrossCheckError(f"fmi: got {fmi!r}, expected 2 or 3")
    return (Path(root) / "fmus" / FMI_FOLDERS[fmi] / FMI_TYPE / (platform or host_platform(fmi)) / TOOL_NAME
            / (version or tool_version()) / model)


def _literal(value, integer: bool) -> str:
    if integer:
        return str(int(value))
    v = float(value)
    if not math.isfinite(v):
        raise CrossCheckError(f"CSV value: got {v!r}, expected a finite number (the cross-check CSV rules "
                              "allow numbers only)")
    return repr(v)


def write_csv(path: Path, table: np.ndarray) -> int:
    """Write a structured array (first field ``time``) as a cross-check CSV; returns its size in bytes.

    Raises
    ------
    CrossCheckError
        A field that is not a scalar number, a first field that is not ``time``, a
        non-finite value, or a file above :data:`MAX_FILE_BYTES`.
    """
    names = table.dtype.names
    if not names or names[0] != "time":
        raise CrossCheckError(f"{path.name}: got first column {names[0] if names else None!r}, expected 'time'")
    columns = []
    for name in names:
        dtype = table.dtype.fields[name][0]
        if dtype.shape:
            raise CrossCheckError(f"{path.name}: column '{name}' has shape {dtype.shape}, expected a scalar")
        if dtype.kind not in "fiub":
            raise CrossCheckError(f"{path.name}: column '{name}' has type {dtype}, expected a number")
        integer = dtype.kind in _INTEGER_KINDS
        columns.append([_literal(v, integer) for v in table[name]])
    lines = [",".join(f'"{n}"' for n in names)]
    lines += [",".join(row) for row in zip(*columns)]
    text = "\n".join(lines) + "\n"
    size = len(text.encode("utf-8"))
    if size > MAX_FILE_BYTES:
        raise CrossCheckError(f"{path.name}: got {size} bytes, expected at most {MAX_FILE_BYTES} (fmi-cross-check "
                              "rule); shorten the horizon or coarsen the step")
    path.write_text(text, encoding="utf-8")
    return size


def read_csv(path: Path) -> np.ndarray:
    """Read and check a cross-check CSV; returns a structured array of float64 columns.

    Checks the CSV rules: a header of double-quoted, unique names, the first ``time``; the
    same number of fields in every row, no empty field, no trailing separator; every value a
    finite number; time non-decreasing (repeated times mark discontinuities).

    Raises
    ------
    CrossCheckError
        Naming the file, the line and what was found.
    """
    path = Path(path)
    lines = path.read_text(encoding="utf-8").splitlines()
    if len(lines) < 2:
        raise CrossCheckError(f"{path.name}: got {len(lines)} line(s), expected a header and at least one row")
    fields = lines[0].split(",")
    names = []
    for f in fields:
        if len(f) < 3 or f[0] != '"' or f[-1] != '"' or '"' in f[1:-1]:
            raise CrossCheckError(f"{path.name}: header field {f!r}: expected a name in double quotes")
        names.append(f[1:-1])
    if names[0] != "time":
        raise CrossCheckError(f"{path.name}: got first column {names[0]!r}, expected 'time'")
    if len(set(names)) != len(names):
        raise CrossCheckError(f"{path.name}: got repeated column names, expected unique names")
    rows = []
    for i, line in enumerate(lines[1:], start=2):
        cells = line.split(",")
        if len(cells) != len(names):
            raise CrossCheckError(f"{path.name}: line {i}: got {len(cells)} fields, expected {len(names)}")
        try:
            row = [float(c) for c in cells]
        except ValueError:
            raise CrossCheckError(f"{path.name}: line {i}: got {line[:80]!r}, expected numbers only") from None
        if not all(math.isfinite(v) for v in row) or any(c.strip() != c or not c for c in cells):
            raise CrossCheckError(f"{path.name}: line {i}: got {line[:80]!r}, expected finite numbers, no blanks")
        rows.append(tuple(row))
    table = np.array(rows, dtype=[(n, np.float64) for n in names])
    if np.any(np.diff(table["time"]) < 0):
        k = int(np.argmax(np.diff(table["time"]) < 0))
        raise CrossCheckError(f"{path.name}: time decreases at line {k + 3}: got {table['time'][k + 1]!r} after "
                              f"{table['time'][k]!r}, expected non-decreasing times")
    return table


def write_opt(path: Path, start: float, stop: float, step: float, rel_tol: float = REL_TOL) -> None:
    """Write a ``_ref.opt`` file: ``StartTime``, ``StopTime``, ``StepSize``, ``RelTol`` and
    ``OutputIntervalLength`` (= the step: a row per communication point)."""
    values = {"StartTime": start, "StopTime": stop, "StepSize": step, "RelTol": rel_tol,
              "OutputIntervalLength": step}
    path.write_text("".join(f"{k}, {float(v)!r}\n" for k, v in values.items()), encoding="utf-8")


def read_opt(path: Path) -> dict:
    """Read and check a ``_ref.opt`` file; returns {key: float}.

    Raises
    ------
    CrossCheckError
        A line not ``Key, number``, a missing required key (:data:`OPT_KEYS`), StopTime <=
        StartTime, or a StepSize outside (0, StopTime - StartTime].
    """
    path = Path(path)
    opts = {}
    for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        if not line.strip():
            continue
        key, sep, value = line.partition(",")
        try:
            if not sep or "," in value:
                raise ValueError
            opts[key.strip()] = float(value)
        except ValueError:
            raise CrossCheckError(f"{path.name}: line {i}: got {line!r}, expected 'Key, number'") from None
    missing = [k for k in OPT_KEYS if k not in opts]
    if missing:
        raise CrossCheckError(f"{path.name}: got keys {sorted(opts)}, expected also {missing}")
    start, stop, step = opts["StartTime"], opts["StopTime"], opts["StepSize"]
    if not stop > start:
        raise CrossCheckError(f"{path.name}: got StartTime {start!r}, StopTime {stop!r}, expected StopTime > StartTime")
    if not 0.0 < step <= stop - start:
        raise CrossCheckError(f"{path.name}: got StepSize {step!r}, expected 0 < StepSize <= StopTime - StartTime "
                              "(our references are fixed-step)")
    return opts


def model_files(model_dir: Path) -> dict:
    """{kind: path} of the files of one model folder (named after the folder)."""
    model_dir = Path(model_dir)
    name = model_dir.name
    return {"fmu": model_dir / f"{name}.fmu", "in": model_dir / f"{name}_in.csv", "ref": model_dir / f"{name}_ref.csv",
            "opt": model_dir / f"{name}_ref.opt", "readme": model_dir / "ReadMe.txt"}


# --------------------------------------------------------------------------- simulation and comparison


def fmu_ports(fmu: Path) -> tuple:
    """(input names, numeric output names) of an FMU, in model-description order."""
    md = read_model_description(str(fmu))
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    outputs = [v.name for v in md.modelVariables if v.causality == "output" and v.type in NUMERIC_TYPES]
    return inputs, outputs


def simulate_reference(model_dir: Path, output: Optional[Sequence[str]] = None, start_values: Optional[dict] = None,
                       output_interval: Optional[float] = None) -> np.ndarray:
    """Run a model folder's FMU the way its reference was made: plain ``fmpy.simulate_fmu``
    over the ``_ref.opt`` horizon, stepping at ``StepSize``, with the ``_in.csv`` inputs.

    Parameters
    ----------
    model_dir : Path
        A ``.../<Model>/`` folder of the layout.
    output : sequence of str, optional
        Variables to record (default: the ``_ref.csv`` columns).
    start_values : dict, optional
        Parameter values away from the FMU's start values (default: none, the FMU as shipped).
    output_interval : float, optional
        fmpy's communication step (default ``StepSize``; anything else is the pitfall of
        stepping at fmpy's default interval, used by the tests as a negative control).

    Returns
    -------
    ndarray
        fmpy's structured result (``time`` first).
    """
    files = model_files(model_dir)
    if not files["fmu"].is_file():
        raise CrossCheckError(f"{model_dir}: got no {files['fmu'].name}, expected the model's FMU")
    opts = read_opt(files["opt"])
    if output is None:
        output = list(read_csv(files["ref"]).dtype.names[1:])
    inputs, _ = fmu_ports(files["fmu"])
    signals = None
    if inputs:
        if not files["in"].is_file():
            raise CrossCheckError(f"{model_dir.name}: the FMU has inputs {inputs}: got no {files['in'].name}, "
                                  "expected one")
        signals = fmpy_read_csv(str(files["in"]))
    step = opts["StepSize"]
    return fmpy.simulate_fmu(str(files["fmu"]), start_time=opts["StartTime"], stop_time=opts["StopTime"],
                             step_size=step, output_interval=step if output_interval is None else output_interval,
                             relative_tolerance=opts["RelTol"], fmi_type="CoSimulation", input=signals,
                             output=list(output), start_values=dict(start_values or {}))


@dataclass(frozen=True)
class Comparison:
    """The worst deviation of a result from a reference, sample by sample.

    Attributes
    ----------
    ok : bool
        Same time grid and every sample within ``atol + rtol |y_ref|``.
    bitwise : bool
        Same time grid and every compared value identical.
    compared : tuple of str
        Variables compared (those of the reference that the result has).
    max_abs : dict
        {variable: max |y - y_ref|}.
    worst : str or None
        Variable of the largest tolerance ratio, and its time ``worst_time``.
    worst_ratio : float
        max |y - y_ref| / (atol + rtol |y_ref|) (inf where the tolerance is 0 and they differ).
    problems : tuple of str
        Why ``ok`` is False (grid, missing variables, deviations).
    rtol, atol : float
        The tolerance used.
    """

    ok: bool
    bitwise: bool
    compared: tuple
    max_abs: dict
    worst: Optional[str]
    worst_time: Optional[float]
    worst_ratio: float
    problems: tuple
    rtol: float
    atol: float

    def as_dict(self) -> dict:
        worst_abs = max(self.max_abs.values()) if self.max_abs else 0.0
        return {"ok": self.ok, "bitwise": self.bitwise, "compared": len(self.compared), "max_abs": worst_abs,
                "worst": self.worst, "worst_time": self.worst_time,
                "worst_ratio": self.worst_ratio if math.isfinite(self.worst_ratio) else None,
                "rtol": self.rtol, "atol": self.atol, "problems": list(self.problems)}


def compare_results(result: np.ndarray, reference: np.ndarray, rtol: float = LOOP_RTOL, atol: float = LOOP_ATOL,
                    variables: Optional[Sequence[str]] = None) -> Comparison:
    """Compare a result with a reference on the same time grid, sample by sample.

    Parameters
    ----------
    result, reference : ndarray
        Structured arrays, first field ``time`` (fmpy results, or :func:`read_csv`).
    rtol, atol : float
        Per-sample tolerance ``|y - y_ref| <= atol + rtol |y_ref|`` (also for the times, with
        at least 1e-12 s). ``rtol = atol = 0`` asks for identical values.
    variables : sequence of str, optional
        Variables to compare (default: every column of the reference but time); each must be
        in the result.

    Returns
    -------
    Comparison
    """
    if rtol < 0 or atol < 0 or not (math.isfinite(rtol) and math.isfinite(atol)):
        raise CrossCheckError(f"rtol, atol: got {rtol!r}, {atol!r}, expected finite numbers >= 0")
    names = list(variables) if variables is not None else list(reference.dtype.names[1:])
    problems = []
    t, t_ref = np.asarray(result["time"], float), np.asarray(reference["time"], float)
    if t.shape != t_ref.shape:
        problems.append(f"time: got {t.size} samples, expected {t_ref.size}")
    elif np.any(np.abs(t - t_ref) > np.maximum(atol + rtol * np.abs(t_ref), 1e-12)):
        k = int(np.argmax(np.abs(t - t_ref)))
        problems.append(f"time: got {t[k]!r} at sample {k}, expected {t_ref[k]!r}")
    missing = [n for n in names if n not in (result.dtype.names or ())]
    if missing:
        problems.append(f"result: got no {missing}, expected every compared variable")
    if problems:
        return Comparison(False, False, tuple(names), {}, None, None, math.inf, tuple(problems), rtol, atol)
    max_abs, worst, worst_k, worst_ratio, bitwise = {}, None, 0, 0.0, True
    for name in names:
        y, y_ref = np.asarray(result[name], float), np.asarray(reference[name], float)
        err = np.abs(y - y_ref)
        max_abs[name] = float(err.max()) if err.size else 0.0
        bitwise = bitwise and bool(np.array_equal(y, y_ref))
        tol = atol + rtol * np.abs(y_ref)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(err == 0.0, 0.0, np.where(tol > 0.0, err / np.where(tol > 0.0, tol, 1.0), np.inf))
        k = int(np.argmax(ratio)) if ratio.size else 0
        if ratio.size and ratio[k] > worst_ratio:
            worst, worst_k, worst_ratio = name, k, float(ratio[k])
    worst_time = None if worst is None else float(t_ref[worst_k])
    if worst_ratio > 1.0:
        problems.append(f"{worst}: got {float(result[worst][worst_k])!r} at t = {worst_time!r}, expected "
                        f"{float(reference[worst][worst_k])!r} (within {atol:g} + {rtol:g} |y_ref|)")
    return Comparison(not problems, bitwise, tuple(names), max_abs, worst, worst_time, worst_ratio, tuple(problems),
                      rtol, atol)


def loop_agreement(result: np.ndarray, record, instance: str, sampled: bool, rtol: float = LOOP_RTOL,
                   atol: float = LOOP_ATOL) -> Comparison:
    """Compare an fmpy run of one FMU with the closed loop's recording of it.

    The loop's row k holds a sampled component's outputs of the step from t_k (computed from
    its inputs at t_k) and an integrating one's outputs at t_k. In fmpy's result row k holds
    the outputs after the step that ended at t_k, so a sampled FMU's rows 1..N are the loop's
    rows 0..N-1 (its row 0, the outputs after initialization, has no counterpart), and an
    integrating FMU's rows 0..N are the loop's rows 0..N.

    Parameters
    ----------
    result : ndarray
        fmpy's result over N steps (N + 1 rows).
    record : rise_cbf.harness.engines.master.Record
        The loop, with at least N + 1 rows (t_0 .. t_N).
    instance : str
        The FMU's instance name in the loop ('controller', 'plant', 'tracker').
    sampled : bool
        True for controllers and the tracker, False for plants.
    """
    n = len(result) - 1
    prefix = instance + "."
    names = [c[len(prefix):] for c in record.columns if c.startswith(prefix) and c[len(prefix):] in result.dtype.names]
    if len(record.t) < n + 1:
        raise CrossCheckError(f"loop record: got {len(record.t)} rows, expected at least {n + 1}")
    rows = slice(0, n) if sampled else slice(0, n + 1)
    res = result[1:] if sampled else result
    loop = np.zeros(len(res), dtype=[("time", np.float64)] + [(v, np.float64) for v in names])
    loop["time"] = np.asarray(res["time"], float)  # the grids are checked apart (_write_model)
    for v in names:
        loop[v] = record.column(prefix + v)[rows]
    return compare_results(res, loop, rtol, atol, names)


# --------------------------------------------------------------------------- the models and their loops


@dataclass
class LoopRun:
    """A closed loop that supplies input signals.

    Attributes
    ----------
    key : str
        ``paper`` (the paper's three FMUs) or ``<scenario>-fmi<2|3>``.
    description : str
        What ran, for the ReadMe files.
    record : rise_cbf.harness.engines.master.Record
    step : float
    steps : int
        N; the record has N + 1 rows.
    parameters : dict
        {instance: {name: value}} set on each FMU by the loop.
    wall_s : float
    """

    key: str
    description: str
    record: object
    step: float
    steps: int
    parameters: dict
    wall_s: float = 0.0


@dataclass
class ModelSpec:
    """One FMU of the layout.

    Attributes
    ----------
    name : str
        Model folder and file name in the layout.
    fmu : Path
        The built FMU.
    fmi : int
    role : str
        'controller', 'plant' or 'tracker'.
    source : str
        :data:`PAPER_SOURCE` (the paper's FMUs of ``build_all``) or the scenario's name.
    loop : str
        Key of the :class:`LoopRun` that supplies its inputs.
    identity : tuple
        What the FMU is built from (to tell a duplicate from a name clash).
    note : str
        Extra line for the ReadMe (a rename).
    native : bool
        A native (C) FMU: no Python at run time.
    """

    name: str
    fmu: Path
    fmi: int
    role: str
    source: str
    loop: str
    identity: tuple
    note: str = ""
    native: bool = False

    @property
    def sampled(self) -> bool:
        return self.role != "plant"


def _identifier(fmu: Path) -> str:
    md = read_model_description(str(fmu), validate=False)
    return md.coSimulation.modelIdentifier


def native_unavailable() -> Optional[str]:
    """Why the native FMUs cannot be built here (casadi or a C compiler missing), or None."""
    if importlib.util.find_spec("casadi") is None:
        return "casadi is not installed (pip install 'rise-cbf-fmu[native]')"

    try:
        c_compiler()
    except NativeBuildError as err:
        return str(err)
    return None


def _build_native(build_dir: Path) -> tuple:
    """The native builds of the paper's FMUs: (models, {loop key: {role: path}})."""
    out = Path(build_dir) / "native"
    c2 = build_native_controller(PAPER_DESCRIPTION, out)
    c3 = build_native_controller(PAPER_DESCRIPTION, out, fmi_version=3)
    plant = build_native_plant(PAPER_PLANT_REF, out)
    tracker = build_native_tracker(out)
    # FMI 2: the three native FMUs in the paper's loop; FMI 3: the FMI 3 controller in the
    # same loop with the FMI 2 native plant and tracker
    fmus = {"paper-native": {"controller": c2, "plant": plant, "tracker": tracker},
            "paper-native-fmi3": {"controller": c3, "plant": plant, "tracker": tracker}}
    description = ("native", str(Path(PAPER_DESCRIPTION).resolve()))
    models = []
    for role, fmi, path, loop, identity in (
            ("controller", 2, c2, "paper-native", ("controller",) + description),
            ("plant", 2, plant, "paper-native", ("plant", "native", PAPER_PLANT_REF)),
            ("tracker", 2, tracker, "paper-native", ("tracker", "native", "fmu_src/native_plant/c/tracker.c")),
            ("controller", 3, c3, "paper-native-fmi3", ("controller",) + description)):
        identifier = _identifier(Path(path))
        models.append(ModelSpec(identifier + NATIVE_SUFFIX, Path(path), fmi, role, NATIVE_SOURCE, loop, identity,
                                note=f"Model identifier {identifier} (the Python FMU's); called {identifier}"
                                     f"{NATIVE_SUFFIX} in this layout: the native (C) build, beside the Python "
                                     f"{identifier}.", native=True))
    return models, fmus


def build_models(build_dir: Path, scenarios: Optional[Sequence[str]] = None, paper: bool = True,
                 native: Optional[bool] = None) -> tuple:
    """Build the FMUs and list the layout's models.

    Parameters
    ----------
    build_dir : Path
        Where to build (``paper/`` and ``library/`` below it, as ``rise-cbf build`` does).
    scenarios : sequence of str, optional
        Scenario names (default: all of :data:`rise_cbf.scenarios.library.SCENARIOS`).
    paper : bool
        Include the paper's three FMUs of :func:`rise_cbf.harness.build.paper_fmus.build_all`.
    native : bool, optional
        Include the native (C) builds of the paper's FMUs (controller FMI 2 and 3, plant,
        tracker); None: when they can be built here (casadi and a C compiler), else they are
        listed in ``skipped`` with the reason. Only with ``paper``.

    Returns
    -------
    models : list of ModelSpec
    fmus : dict
        {loop key: {role: path}} for the loops to run.
    skipped : list of str
        Duplicates left out, with the reason.
    """
    names = list(SCENARIOS) if scenarios is None else list(scenarios)
    for name in names:
        if name not in SCENARIOS:
            raise CrossCheckError(f"scenario: got {name!r}, expected one of {', '.join(SCENARIOS)}")
    build_dir = Path(build_dir)
    models, fmus, skipped = [], {}, []
    if paper:
        paths = build_all(build_dir / "paper")
        fmus["paper"] = paths
        identities = {"controller": ("controller", str(Path(PAPER_DESCRIPTION).resolve())),
                      "plant": ("plant", PAPER_PLANT_REF), "tracker": ("tracker", "plants/fmu/spiral_tracker.py")}
        for role in ("controller", "plant", "tracker"):
            models.append(ModelSpec(_identifier(paths[role]), Path(paths[role]), 2, role, PAPER_SOURCE, "paper",
                                    identities[role]))
    for name in names:
        scenario = SCENARIOS[name]
        for fmi in (2, 3):
            key = f"{name}-fmi{fmi}"
            paths = build_scenario_fmus(scenario, build_dir / "library", fmi)
            fmus[key] = paths
            for role, identity in (("controller", ("controller", str(Path(scenario.description).resolve()))),
                                   ("plant", ("plant", scenario.plant_ref))):
                spec = ModelSpec(_identifier(paths[role]), Path(paths[role]), fmi, role, name, key, identity)
                clash = next((m for m in models if m.fmi == fmi and m.name == spec.name), None)
                if clash is not None and clash.identity == identity:
                    owner = "the paper's FMUs" if clash.source == PAPER_SOURCE else f"scenario '{clash.source}'"
                    skipped.append(f"{spec.name} (FMI {fmi}) of scenario '{name}': built from the same source as "
                                   f"{spec.name} of {owner}, listed once")
                    continue
                if clash is not None:
                    new = f"{spec.name}_library"
                    spec.note = (f"Model identifier {spec.name}; called {new} in this layout because the paper's "
                                 f"{spec.name} (a different FMU with the same identifier) is already in this folder.")
                    spec.name = new
                models.append(spec)
    if paper and native is not False:
        why = native_unavailable()
        if why is None:
            native_models, native_fmus = _build_native(build_dir)
            models += native_models
            fmus.update(native_fmus)
        elif native:
            raise CrossCheckError(f"native FMUs: cannot build them here: {why}")
        else:
            skipped.append(f"the native (C) FMUs of the paper: not built, {why}")
    return models, fmus, skipped


def _paper_loop(fmus: dict, step: float, steps: int, key: str = "paper") -> LoopRun:
    scenario = SCENARIOS["paper"]
    preset = scenario.presets[PAPER_LOOP_CASE]
    # the preset's plant integrates by Euler (the plant's start value); substeps (unused by
    # Euler) at its start value too, so that every FMU of the loop runs at its start values
    options = RunOptions(preset=PAPER_LOOP_CASE, stop_time=(steps + 1) * step, step=step, substeps=DEFAULT_SUBSTEPS)
    spec = coupled_system(scenario, fmus, options)
    t0 = time.perf_counter()
    record = run_spec(spec, options.tool, options.coupling)[0]
    parameters = {c.name: dict(c.parameters) for c in spec.components}
    names = {role: Path(path).stem for role, path in fmus.items()}
    chain = (f"{names['tracker']} -> {names['controller']} -> {names['plant']}" if key != "paper" else
             "SpiralTracker -> RiseCbfController -> PaperPlant")
    description = (f"the paper's closed loop, preset '{preset.name}' ({preset.description}) of scenario 'paper', "
                   "with rise_cbf.harness.runs.scenario_run.coupled_system and rise_cbf.harness.engines.dispatch.run_spec: "
                   f"{chain}, Gauss-Seidel, step h = {step!r} s, {steps + 1} steps "
                   f"(recorded at t = 0 .. {steps} h), every FMU at its start values (the preset's controller "
                   f"parameters {parameters['controller']} and plant parameters {parameters['plant']} are the "
                   "start values)")
    return LoopRun(key, description, record, step, steps, parameters, time.perf_counter() - t0)


def _scenario_loop(name: str, fmi: int, fmus: dict, step: float, steps: int) -> LoopRun:
    scenario = SCENARIOS[name]
    options = RunOptions(fmi=fmi, stop_time=(steps + 1) * step, step=step)
    t0 = time.perf_counter()
    record, _ = run_scenario(scenario, fmus, options)
    # what run_scenario sets on the co-simulation plant (scenario_run.coupled_system)
    plant = dict(scenario.plant_parameters)
    if scenario.x0 is not None:
        plant.update({f"x0[{i + 1}]": float(v) for i, v in enumerate(scenario.x0)})
    plant.update(integrator="rk4", substeps=options.substeps)
    parameters = {"controller": dict(scenario.controller_parameters), "plant": plant}
    if "tracker" in fmus:
        parameters["tracker"] = {}
    description = (f"scenario '{name}' ({scenario.summary}) with rise_cbf.harness.runs.scenario_run.run_scenario, FMI {fmi} "
                   f"co-simulation, step h = {step!r} s, {steps + 1} steps (recorded at t = 0 .. {steps} h); the "
                   f"plant ran with {plant}, the "
                   f"controller with {parameters['controller'] or 'its start values'}")
    return LoopRun(f"{name}-fmi{fmi}", description, record, step, steps, parameters, time.perf_counter() - t0)


def _check_loop(loop: LoopRun) -> None:
    """The FMUs must be happy with the reference step: loop completed, every QP optimal."""
    record = loop.record
    if not record.completed or len(record.t) != loop.steps + 1:
        raise CrossCheckError(f"closed loop {loop.key}: got {len(record.t)} of {loop.steps + 1} steps "
                              f"({record.error}), expected a complete run at h = {loop.step!r} s")
    status = [c for c in record.columns if c.endswith(".qp_status")]
    for c in status:
        values = record.column(c)
        if np.any(values != 1):
            k = int(np.argmax(values != 1))
            raise CrossCheckError(f"closed loop {loop.key}: {c} got {int(values[k])} at t = {record.t[k]!r}, "
                                  f"expected 1 (optimal) at every step of h = {loop.step!r} s")


def _start_value(variable):
    if variable.start is None:
        return None
    if variable.type == "Boolean":
        return str(variable.start).lower() in ("true", "1")
    if variable.type in ("String", "Enumeration"):
        return str(variable.start)
    return float(variable.start)


def off_start_values(fmu: Path, parameters: dict) -> dict:
    """The parameters whose value differs from the FMU's start value."""
    variables = {v.name: v for v in read_model_description(str(fmu), validate=False).modelVariables}
    off = {}
    for name, value in parameters.items():
        if name not in variables:
            raise CrossCheckError(f"loop parameter: got {name!r}, expected a variable of {Path(fmu).name}")
        start = _start_value(variables[name])
        same = (start == value) if isinstance(start, (str, bool)) or isinstance(value, (str, bool)) else \
            (start is not None and float(start) == float(value))
        if not same:
            off[name] = value
    return off


def _loop_signal(record, instance: str, name: str, rows: int) -> tuple:
    suffix = "." + name
    sources = [c for c in record.columns if c.endswith(suffix) and not c.startswith(instance + ".")]
    if len(sources) != 1:
        raise CrossCheckError(f"input '{name}' of '{instance}': got recorded sources {sources}, expected exactly one "
                              f"column '<instance>.{name}' of another FMU in the loop")
    return np.asarray(record.column(sources[0])[:rows], dtype=float), sources[0]


# --------------------------------------------------------------------------- writing one model


def _readme(spec: ModelSpec, loop: LoopRun, platform: str, version: str, inputs: list, outputs: list, sources: dict,
            check: Comparison, start_effect: Optional[Comparison], off: dict, model_description) -> str:
    fmi_pkg = "pythonfmu" if spec.fmi == 2 else "pythonfmu3"
    stop = loop.steps * loop.step
    built_with = (f"a native (C) build: CasADi {_package_version('casadi')} code generation and gcc, no Python at "
                  "run time" if spec.native else f"built with {fmi_pkg} {_package_version(fmi_pkg)}")
    lines = [
        f"{spec.name}: FMI {FMI_FOLDERS[spec.fmi]} co-simulation FMU, platform {platform}",
        f"Exported by {TOOL_NAME} {version} (Python package rise-cbf-fmu, {built_with}).",
        f"What it is: {model_description.description or spec.role} ({spec.role} of "
        + ("the paper's Sec. V example, as `rise-cbf paper` runs it" if spec.source == PAPER_SOURCE
           else "the paper's Sec. V example, native (C) build (docs/native_controller.md, docs/native_plants.md)"
           if spec.source == NATIVE_SOURCE else f"scenario '{spec.source}' of the plant library") + ").",
    ]
    if spec.note:
        lines.append(spec.note)
    lines += [
        "",
        "How the reference was made (command: rise-cbf cross-check --out DIR; code: harness/cross_check/references.py)",
        f"1. Inputs ({spec.name}_in.csv): " + (
            "recorded in a closed loop of our FMUs: " + loop.description + ". Columns: "
            + ", ".join(f"{n} <- {sources[n]}" for n in inputs) + ". Row t_k is the value the loop set before "
            "doStep(t_k, h)." if inputs else "none (the FMU has no inputs)."),
        f"2. Reference ({spec.name}_ref.csv): the FMU as shipped, every parameter at its start value in "
        "modelDescription.xml, run by fmpy " + _package_version("fmpy") + ":",
        f"   fmpy.simulate_fmu('{spec.name}.fmu', start_time=0.0, stop_time={stop!r}, step_size={loop.step!r},",
        f"       output_interval={loop.step!r}, relative_tolerance={REL_TOL!r}, fmi_type='CoSimulation',",
        "       input=" + (f"fmpy.util.read_csv('{spec.name}_in.csv')" if inputs else "None")
        + f", output=<the {len(outputs)} columns of {spec.name}_ref.csv>)",
        "   (output_interval = step_size matters: fmpy steps a co-simulation FMU at output_interval.)",
        f"   Outputs recorded: every Real and Integer output ({', '.join(outputs)}).",
        "3. Check against the closed loop's own recording of this FMU:",
    ]
    if off:
        lines.append(f"   The loop ran this FMU with {off} (not the start values), so the FMU was run once more with "
                     f"those values and compared with the loop: {_describe(check)}. The reference itself (start "
                     f"values) differs from the loop by up to {max(start_effect.max_abs.values()):.3g} "
                     "(the effect of the start values, e.g. one explicit Euler step per communication step "
                     "instead of RK4; not an error).")
    else:
        lines.append(f"   {_describe(check)}.")
    lines += [
        "",
        "Timing conventions",
        f"- Communication points t_k = k h, h = {loop.step!r} s = 2^{int(math.log2(loop.step))} s exactly, "
        f"k = 0..{loop.steps}, StopTime = {stop!r} s. The step is a power of two on purpose: every t_k, "
        "t_(k+1) - t_k and running sum t + h is then exact, so every importer passes the FMU the same numbers. "
        "With a decimal step the last-bit differences between importers are amplified by the RISE observer's "
        "sign term (we measured d_hat values 4e-3 apart for the time-varying scenario's controller at h = 5e-4).",
        "- Inputs are read at the communication points only (canInterpolateInputs = false); step at StepSize "
        "so that no interpolation between rows of _in.csv is needed.",
        "- Row t_k of _ref.csv holds the outputs after doStep(t_(k-1), h) (row 0: after initialization). "
        + ("This FMU is sampled: its outputs at t_k were computed from its inputs at t_(k-1) and are held over "
           "[t_(k-1), t_k)." if spec.sampled else
           "This FMU integrates over each step: its outputs at t_k are the state at t_k."),
        "",
        "Running it",
        ("- needsExecutionTool = false: compiled C (binaries/ and sources/), no Python and no third-party library "
         "at run time (libm only); any FMI host loads it as it is (tested with fmpy in a venv holding fmpy alone, "
         "and with libcosimpy: tests/test_native_portability.py, tests/host_safety/)." if spec.native else
         "- needsExecutionTool = true: the FMU runs Python code in the host process's interpreter. It bundles "
         f"{fmi_pkg}'s runtime and our own packages; the host needs Python 3 with the third-party dependencies of "
         "rise-cbf-fmu (numpy, scipy, osqp, python-control; see its pyproject.toml). A Python host (fmpy, "
         "libcosimpy) works as is; a C host needs LD_PRELOAD=<libpython3.x.so> and PYTHONPATH=<site-packages with "
         "those packages>."),
        "- Step at StepSize: with fmpy pass output_interval = StepSize (fmpy's default interval for a "
        "co-simulation FMU without a DefaultExperiment is about StopTime/500); from the command line:",
        f"  fmpy simulate {spec.name}.fmu --stop-time {stop!r} --output-interval {loop.step!r}"
        + (f" --input-file {spec.name}_in.csv" if inputs else ""),
        "- On the same host and Python stack the reference is reproduced bit for bit (checked by "
        "tests/test_cross_check.py). RelTol is not used by these fixed-step FMUs.",
    ]
    return "\n".join(lines) + "\n"


def _describe(c: Comparison) -> str:
    if not c.ok:
        return "MISMATCH: " + "; ".join(c.problems)
    worst = max(c.max_abs.values()) if c.max_abs else 0.0
    how = "identical bit for bit" if c.bitwise else f"max |difference| {worst:.3g}"
    return f"{len(c.compared)} outputs compared over every communication point, {how}"


def _write_model(spec: ModelSpec, loop: LoopRun, root: Path, version: str) -> dict:
    t0 = time.perf_counter()
    platform = host_platform(spec.fmi)
    md = read_model_description(str(spec.fmu))
    if md.coSimulation is None:
        raise CrossCheckError(f"{spec.fmu.name}: got no co-simulation interface, expected one (layout type 'cs')")
    with zipfile.ZipFile(spec.fmu) as zf:
        binaries = sorted({n.split("/")[1] for n in zf.namelist() if n.startswith("binaries/") and n.count("/") >= 2})
    if platform not in binaries:
        raise CrossCheckError(f"{spec.fmu.name}: got binaries for {binaries}, expected one for the host "
                              f"platform '{platform}'")
    model_dir = layout_dir(root, spec.fmi, spec.name, version, platform)
    if model_dir.exists():
        shutil.rmtree(model_dir)
    model_dir.mkdir(parents=True)
    files = model_files(model_dir)
    shutil.copyfile(spec.fmu, files["fmu"])
    inputs, outputs = fmu_ports(spec.fmu)
    n = loop.steps
    grid = loop.step * np.arange(n + 1)
    if not np.array_equal(np.asarray(loop.record.t[:n + 1], float), grid):
        raise CrossCheckError(f"closed loop {loop.key}: got times differing from k h, expected the exact grid")
    sources = {}
    if inputs:
        table = np.zeros(n + 1, dtype=[("time", np.float64)] + [(v, np.float64) for v in inputs])
        table["time"] = grid
        for v in inputs:
            table[v], sources[v] = _loop_signal(loop.record, spec.role, v, n + 1)
        write_csv(files["in"], table)
    write_opt(files["opt"], 0.0, n * loop.step, loop.step)
    result = simulate_reference(model_dir, output=outputs)
    if not np.array_equal(np.asarray(result["time"], float), grid):
        raise CrossCheckError(f"{spec.name}: fmpy's communication points differ from k h, expected the exact grid")
    # fmpy groups its result by type (Reals, then Integers); the reference keeps the model
    # description's order (the controllers' monitor outputs mix Reals after Integers)
    result = recfunctions.repack_fields(result[["time"] + list(outputs)])
    write_csv(files["ref"], result)
    back = read_csv(files["ref"])
    if not compare_results(back, result, 0.0, 0.0).bitwise:
        raise CrossCheckError(f"{files['ref'].name}: got values that do not read back bit for bit, expected a "
                              "round trip")
    off = off_start_values(spec.fmu, loop.parameters.get(spec.role, {}))
    start_effect = None
    if off:
        start_effect = loop_agreement(result, loop.record, spec.role, spec.sampled)
        replay = simulate_reference(model_dir, output=outputs, start_values=off)
        check = loop_agreement(replay, loop.record, spec.role, spec.sampled)
    else:
        check = loop_agreement(result, loop.record, spec.role, spec.sampled)
    files["readme"].write_text(_readme(spec, loop, platform, version, inputs, outputs, sources, check, start_effect,
                                       off, md), encoding="utf-8")
    return {"model": spec.name, "fmi": FMI_FOLDERS[spec.fmi], "platform": platform, "role": spec.role,
            "source": spec.source, "dir": str(model_dir.relative_to(root)), "inputs": inputs,
            "outputs": outputs, "rows": int(len(result)), "step": loop.step, "stop_time": n * loop.step,
            "loop": loop.key, "loop_parameters_off_start": {k: v for k, v in off.items()},
            "check": check.as_dict(), "start_value_effect": start_effect.as_dict() if start_effect else None,
            "bytes": {k: p.stat().st_size for k, p in files.items() if p.is_file()},
            "ok": check.ok, "wall_s": round(time.perf_counter() - t0, 3)}


# --------------------------------------------------------------------------- the whole layout


def write_cross_check(root: Path, build_dir: Optional[Path] = None, scenarios: Optional[Sequence[str]] = None,
                      paper: bool = True, log: Optional[Callable[[str], None]] = None,
                      native: Optional[bool] = None) -> dict:
    """Build the FMUs and write the cross-check layout with references for every one.

    Parameters
    ----------
    root : Path
        Root of the layout (``root/fmus/...``; ``root/cross_check_summary.json``).
    build_dir : Path, optional
        Where to build the FMUs (kept); a temporary folder, removed afterwards, when None.
    scenarios : sequence of str, optional
        Scenario names (default: every scenario).
    paper : bool
        Include the paper's three FMUs.
    log : callable, optional
        ``log(line)`` for progress lines.
    native : bool, optional
        Include the native (C) builds of the paper's FMUs (:func:`build_models`).

    Returns
    -------
    dict
        The summary (also written to ``root/cross_check_summary.json``): ``models`` (one dict
        per model: files, horizon, ``check`` = agreement with the closed loop), ``skipped``,
        ``loops``, ``ok``, ``wall_s``.

    Raises
    ------
    CrossCheckError
        A loop that did not complete or had a non-optimal QP at the reference step, a file
        over 1 MB, an FMU without a binary for this host.
    """
    t0 = time.perf_counter()
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    say = log or (lambda line: None)
    version = tool_version()
    with tempfile.TemporaryDirectory(prefix="rise_cbf_xc_") as tmp:
        build = Path(build_dir) if build_dir is not None else Path(tmp)
        models, fmus, skipped = build_models(build, scenarios, paper, native)
        say(f"built the FMUs of {len(models)} models into {build} ({time.perf_counter() - t0:.1f} s)")

        loops = {}
        for key, paths in fmus.items():
            if not any(m.loop == key for m in models):
                continue  # every FMU of it is listed once, from another loop (the paper scenario's FMI 2)
            if key == "paper" or key.startswith("paper-native"):
                loops[key] = _paper_loop(paths, reference_step(SCENARIOS["paper"].step), STEPS, key)
            else:
                name, _, fmi = key.rpartition("-fmi")
                loops[key] = _scenario_loop(name, int(fmi), paths, reference_step(SCENARIOS[name].step), STEPS)
            _check_loop(loops[key])
        say(f"ran {len(loops)} closed loops of {STEPS + 1} steps ({time.perf_counter() - t0:.1f} s)")
        results = []
        for spec in models:
            results.append(_write_model(spec, loops[spec.loop], root, version))
            r = results[-1]
            say(f"  {r['dir']}: {r['rows']} rows, {_describe_short(r['check'])}")
    summary = {"tool": TOOL_NAME, "version": version, "fmpy": _package_version("fmpy"), "steps": STEPS,
               "rel_tol": REL_TOL, "loop_rtol": LOOP_RTOL, "loop_atol": LOOP_ATOL, "models": results,
               "skipped": skipped,
               "loops": {k: {"description": v.description, "step": v.step, "steps": v.steps,
                             "wall_s": round(v.wall_s, 3)} for k, v in loops.items()},
               "ok": all(r["ok"] for r in results), "wall_s": round(time.perf_counter() - t0, 2)}
    with open(root / SUMMARY_NAME, "w") as fh:
        json.dump(summary, fh, indent=2)
        fh.write("\n")
    return summary


def _describe_short(check: dict) -> str:
    if not check["ok"]:
        return "MISMATCH with the closed loop: " + "; ".join(check["problems"])
    if check["bitwise"]:
        return f"closed loop reproduced bit for bit ({check['compared']} outputs)"
    return f"closed loop reproduced to {check['max_abs']:.3g} ({check['compared']} outputs)"


def check_model_dir(model_dir: Path) -> list:
    """The problems of one model folder of the layout (empty when it is as the rules ask).

    Checks the files (``.fmu``, ``_ref.csv``, ``_ref.opt``, ``ReadMe.txt``, and ``_in.csv``
    exactly when the FMU has inputs), their formats (:func:`read_csv`, :func:`read_opt`), that
    the CSV columns are the FMU's inputs / outputs, that the reference spans StartTime to
    StopTime at StepSize, the FMI version folder and the 1 MB limit.
    """
    model_dir = Path(model_dir)
    files = model_files(model_dir)
    problems = []
    for kind in ("fmu", "ref", "opt", "readme"):
        if not files[kind].is_file():
            problems.append(f"{model_dir.name}: got no {files[kind].name}, expected one")
    if problems:
        return problems
    for p in model_dir.iterdir():
        if p.suffix != ".fmu" and p.stat().st_size > MAX_FILE_BYTES:
            problems.append(f"{p.name}: got {p.stat().st_size} bytes, expected at most {MAX_FILE_BYTES}")
    md = read_model_description(str(files["fmu"]))
    version_folder = model_dir.parents[4].name
    if md.fmiVersion != version_folder:
        problems.append(f"{files['fmu'].name}: got FMI {md.fmiVersion}, expected FMI {version_folder} (its folder)")
    inputs, outputs = fmu_ports(files["fmu"])
    try:
        opts = read_opt(files["opt"])
        ref = read_csv(files["ref"])
    except CrossCheckError as err:
        return problems + [str(err)]
    extra = [n for n in ref.dtype.names[1:] if n not in outputs]
    if extra:
        problems.append(f"{files['ref'].name}: got columns {extra}, expected outputs of the FMU only")
    t = ref["time"]
    if t[0] != opts["StartTime"] or not math.isclose(t[-1], opts["StopTime"], rel_tol=1e-12):
        problems.append(f"{files['ref'].name}: got times {t[0]!r}..{t[-1]!r}, expected StartTime "
                        f"{opts['StartTime']!r}..StopTime {opts['StopTime']!r}")
    if t.size > 1 and not np.allclose(np.diff(t), opts["StepSize"], rtol=1e-9, atol=0.0):
        problems.append(f"{files['ref'].name}: got time steps {np.diff(t).min()!r}..{np.diff(t).max()!r}, "
                        f"expected StepSize {opts['StepSize']!r}")
    if inputs:
        if not files["in"].is_file():
            problems.append(f"{model_dir.name}: the FMU has inputs {inputs}: got no {files['in'].name}, expected one")
        else:
            try:
                cols = list(read_csv(files["in"]).dtype.names[1:])
            except CrossCheckError as err:
                problems.append(str(err))
            else:
                if cols != inputs:
                    problems.append(f"{files['in'].name}: got columns {cols}, expected the FMU's inputs {inputs}")
    elif files["in"].is_file():
        problems.append(f"{files['in'].name}: got an input file, expected none (the FMU has no inputs)")
    return problems


def model_dirs(root: Path) -> list:
    """Every ``<Model>`` folder of a layout (``root/fmus/<v>/<type>/<platform>/<tool>/<version>/<Model>``)."""
    return sorted(p for p in (Path(root) / "fmus").glob("*/*/*/*/*/*") if p.is_dir())


# --------------------------------------------------------------------------- command line


def main(args) -> int:
    """Run ``rise-cbf cross-check``; 0 when every reference agrees with its closed loop, 1 if
    not, 2 on bad arguments or a failed generation."""
    scenarios = None
    if args.scenarios is not None:
        scenarios = [s.strip() for s in args.scenarios.split(",") if s.strip()]
        bad = [s for s in scenarios if s not in SCENARIOS]
        if bad or not scenarios:
            print(f"rise-cbf cross-check: --scenarios: got {args.scenarios!r}, expected a comma-separated subset of "
                  f"{', '.join(SCENARIOS)}", file=sys.stderr)
            return 2
    try:
        summary = write_cross_check(Path(args.out), None if args.build_dir is None else Path(args.build_dir),
                                    scenarios, paper=not args.no_paper, log=print,
                                    native=False if getattr(args, "no_native", False) else None)
    except CrossCheckError as err:
        print(f"rise-cbf cross-check: {err}", file=sys.stderr)
        return 2
    n_bit = sum(r["check"]["bitwise"] for r in summary["models"])
    for line in summary["skipped"]:
        print(f"skipped {line}")
    print(f"wrote {len(summary['models'])} models into {Path(args.out) / 'fmus'} and {SUMMARY_NAME} "
          f"({summary['wall_s']:.0f} s); closed loop reproduced bit for bit by {n_bit} of {len(summary['models'])}"
          + ("" if summary["ok"] else "; MISMATCHES: see above"))
    return 0 if summary["ok"] else 1


__all__ = ["CrossCheckError", "Comparison", "LoopRun", "ModelSpec", "NATIVE_SOURCE", "NATIVE_SUFFIX",
           "build_models", "check_model_dir", "native_unavailable",
           "compare_results", "host_platform", "layout_dir", "loop_agreement", "main", "model_dirs", "model_files",
           "off_start_values", "read_csv", "read_opt", "reference_step", "simulate_reference", "tool_version",
           "write_csv", "write_cross_check", "write_opt"]
