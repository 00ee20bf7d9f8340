"""What ``paper``, ``run`` and ``matrix`` check before anything is built: the output folder,
names from a list, the horizon against the step, ``--set`` against the controller's
parameters."""
from __future__ import annotations

from pathlib import Path

from rise_cbf.rise_cbf_filter.system import load_description

from rise_cbf.harness.build.controller import controller_parameter_table
from rise_cbf.harness.engines.tools import resolve_coupling
from rise_cbf.harness.runs.loop_settings import controller_parameters

#: Files that mark a folder as holding a run's results (``paper``/``run``: summary.json, ``matrix``).
RESULT_FILES = ("summary.json", "matrix.json")


def check_out(out: Path, force: bool) -> None:
    """Refuse an ``--out`` folder that holds another run's results, unless ``--force``."""
    found = [name for name in RESULT_FILES if (Path(out) / name).exists()]
    if found and not force:
        raise ValueError(f"--out {out}: got a folder holding another run's results ({', '.join(found)}), expected "
                         "an empty or new folder; pass --force to overwrite them")


def scenario_names(text, allowed) -> list:
    """The comma-separated names of ``text``, each one of ``allowed`` (ValueError otherwise)."""
    names = [s.strip() for s in text.split(",") if s.strip()]
    for name in names:
        if name not in allowed:
            raise ValueError(f"got {name!r}, expected one of {', '.join(allowed)}")
    return names


def check_settings(scenario, options) -> None:
    """``--set`` names, types and the derived settings, against the parameters the
    controller FMU built from the scenario's description will have: before any build."""
    types, starts = controller_parameter_table(scenario.description)
    controller_parameters(dict(scenario.controller_parameters), options.controller_parameters or {}, options.loop,
                          types, starts, resolve_coupling(options.tool, options.coupling),
                          load_description(scenario.description).n,
                          f"the controller of {Path(scenario.description).name}")


def check_multiple(stop: float, step: float, what: str = "") -> None:
    """The horizon must be a whole number (>= 3) of steps."""
    n = stop / step
    if abs(n - round(n)) > 1e-6 or round(n) < 3:
        raise ValueError(f"{what}--stop-time {stop:g} must be a multiple (>= 3) of --step {step:g}")
