"""Run scenario jobs (one scenario x mode x FMI version x interface each) in parallel
processes, each writing its CSV and plots; used by ``rise-cbf run`` and ``rise-cbf matrix``."""
from __future__ import annotations

import csv
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Optional, Sequence, Union

import numpy as np
from rise_cbf.rise_cbf_filter.system import load_description

from rise_cbf.scenarios.library import RUNNABLE as SCENARIOS  # with the large ones (the swarm)
from rise_cbf.scenarios.scenario import Scenario

from rise_cbf.harness.engines.tools import EXTERNAL, resolve_coupling
from rise_cbf.harness.runs.plant_binding import CouplingError
from rise_cbf.harness.runs.processes import RunNotStarted, error_text, progress_callback, run_in_processes
from rise_cbf.harness.runs.report import write_run_reports
from rise_cbf.harness.runs.scenario_run import RunOptions, build_scenario_fmus, check_backend, coupled_system, run_scenario, \
    scenario_binding, scenario_signals


@dataclass(frozen=True)
class Job:
    """One run of the matrix.

    Attributes
    ----------
    scenario : str or Scenario
        A library scenario's name, or a scenario of the user's own (``run --system D
        --plant P``: :class:`rise_cbf.scenarios.scenario.Scenario` with ``plant_fmu``).
    options : RunOptions
    """

    scenario: Union[str, Scenario]
    options: RunOptions

    @property
    def definition(self) -> Scenario:
        """The :class:`rise_cbf.scenarios.scenario.Scenario` that runs."""
        if isinstance(self.scenario, Scenario):
            return self.scenario
        return SCENARIOS[self.scenario]

    @property
    def name(self) -> str:
        return self.definition.name

    @property
    def fmu_key(self) -> tuple:
        """Jobs with the same key share their FMUs (built once). The native backend's plant is
        co-simulation only (model exchange runs the Python plant): its key has the interface."""
        d, o = self.definition, self.options
        key = d.name, None if d.plant_fmu is None else str(d.plant_fmu), o.fmi, o.backend
        return key + (o.interface,) if o.backend == "native" else key

    @property
    def label(self) -> str:
        o = self.options
        mode = o.mode or "default"
        solver = f"-{o.me_solver}" if o.interface == "me" else ""
        engine = "" if o.tool == "fmpy" else f"_{o.tool}"
        engine += "_jacobi" if (o.tool == "fmpy" and o.coupling == "jacobi") else ""
        if o.preset is not None:  # the paper's cases: <case>.csv, <case>_trajectory.png, ... as before
            return f"{o.preset}{engine}"
        return f"{self.name}_{mode}_fmi{o.fmi}_{o.interface}{solver}{engine}"

    @property
    def ssp_name(self) -> str:
        """The kept SSP's name: the label, prefixed by the scenario for a preset (``paper-rise``)."""
        return f"{self.name}-{self.label}" if self.options.preset is not None else self.label

    def steps(self) -> int:
        sc = self.definition
        return int(round((self.options.stop_time or sc.stop_time) / (self.options.step or sc.step)))


def run_job_to_files(slot: int, job: Job, fmus: dict, out_dir: str, csv_interval: float, keep_ssp: bool) -> dict:
    """Run one job from its SSP (kept as ``ssp/<label>.ssp`` when ``keep_ssp``), write
    ``<label>.csv``, ``<label>_states.png`` (``<label>_trajectory.png``, the paper's
    figure, for a preset of a scenario with a tracker), ``<label>_dtilde.png``,
    ``<label>_barrier.png`` and, for 2 states, ``<label>_xy.png`` (the reports get the
    description: units, names, input limits, the boundary of S)."""
    scenario = job.definition
    out = Path(out_dir)
    ssp = out / "ssp" / f"{job.ssp_name}.ssp" if keep_ssp else None
    system = load_description(scenario.description)  # once per run: the run and its reports share it
    binding = scenario_binding(scenario, system, fmus["plant"], job.options.plant_parameters)
    record, summary = run_scenario(scenario, fmus, job.options, progress=progress_callback(slot), ssp_path=ssp,
                                   system=system, binding=binding)
    summary["label"] = job.label
    if ssp is not None:
        summary["ssp"] = str(ssp.relative_to(out))
    if len(record.t) >= 3:
        sig = scenario_signals(system, binding, record, summary.get("description_parameters") or {},
                               resolve_coupling(job.options.tool, job.options.coupling))
        step = job.options.step or scenario.step
        write_run_reports(record, summary, sig, system.state_names, out, job.label,
                          every=max(1, int(round(csv_interval / step))),
                          trajectory=job.options.preset is not None and "tracker.xd[1]" in record.columns,
                          system=system)
    summary["fmu_log_tail"] = {k: v[-10:] for k, v in record.logs.items() if v}
    return summary


def job_systems(jobs: Sequence[Job]) -> dict:
    """{description file: its loaded description}, each description loaded once."""
    systems = {}
    for job in jobs:
        key = Path(job.definition.description).resolve()
        if key not in systems:
            systems[key] = load_description(key)
    return systems


def _system_of(job: Job, systems: Optional[dict]):
    return None if systems is None else systems[Path(job.definition.description).resolve()]


def build_job_fmus(jobs: Sequence[Job], fmu_dir: Path, systems: Optional[dict] = None) -> dict:
    """{job.fmu_key: {"controller": path, "plant": path, ...}}, each built once
    (``systems``: :func:`job_systems`, when the caller has loaded them)."""
    built = {}
    for job in jobs:
        if job.fmu_key not in built:
            built[job.fmu_key] = {k: str(v) for k, v in
                                  build_scenario_fmus(job.definition, fmu_dir, job.options.fmi,
                                                      system=_system_of(job, systems),
                                                      backend=job.options.backend,
                                                      interface=job.options.interface).items()}
    return built


def check_jobs(jobs: Sequence[Job], fmus: dict, systems: Optional[dict] = None) -> None:
    """Make every job's system (controller parameters typed by its FMU, bound, noise,
    coupling, the plant bound to the description) without running anything: a bad
    ``--set`` or a plant that does not fit fails here, before any run.

    Raises
    ------
    rise_cbf.harness.runs.loop_settings.SettingError
    rise_cbf.harness.runs.plant_binding.CouplingError
        For a user's plant (a library plant that does not fit is left to its job: its
        row reports it).
    """
    for job in jobs:
        try:
            coupled_system(job.definition, fmus[job.fmu_key], job.options, system=_system_of(job, systems))
        except CouplingError:
            if job.definition.plant_fmu is not None:
                raise


def run_jobs(jobs: Sequence[Job], out_dir: Path, workers: Optional[int] = None, csv_interval: float = 0.01,
             show_progress: bool = True, keep_ssp: bool = False) -> list:
    """Build the FMUs once, check every job (:func:`check_jobs`), then run them in up to
    ``workers`` processes (spawned). A native backend's tools (a C compiler, CasADi) are
    checked before anything is built (:func:`rise_cbf.harness.runs.scenario_run.check_backend`)."""
    for backend in dict.fromkeys(job.options.backend for job in jobs):
        check_backend(backend)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    systems = job_systems(jobs)
    fmus = build_job_fmus(jobs, out_dir / "fmus", systems)
    check_jobs(jobs, fmus, systems)
    outcomes = run_in_processes(run_job_to_files, [(job, fmus[job.fmu_key], str(out_dir),
                                                    csv_interval, keep_ssp) for job in jobs],
                                sum(j.steps() for j in jobs), workers, show_progress)
    summaries = []
    for job, (summary, error) in zip(jobs, outcomes):
        if error is not None:  # one failed run must not sink the matrix; report it
            summary = {"label": job.label, "scenario": job.name, "case": job.options.preset or job.name,
                       "mode": job.options.mode,
                       "fmi": job.options.fmi, "interface": job.options.interface, "tool": job.options.tool,
                       "backend": job.options.backend, "completed": False,
                       "error": str(error) if isinstance(error, RunNotStarted) else error_text(error),
                       "options": asdict(job.options)}
        summaries.append(summary)
    compare_engines(summaries, out_dir)
    return summaries


#: Verdicts that must agree between the engines for the same scenario and mode.
AGREEING_VERDICTS = ("completed", "safe", "identified", "gain_condition_met", "qp_failures")


def _csv_columns(path: Path) -> tuple:
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array(rows[1:], dtype=float)


def compare_engines(summaries: list, out_dir: Path) -> None:
    """For every libcosim or ecos row, the fmpy row of the same scenario, mode, FMI version
    and co-simulation (Jacobi if there is one, else Gauss-Seidel): add ``engine_reference``
    (its label and coupling), ``engine_gap`` (largest difference of any plant output or
    barrier over the CSV rows, written with 10 significant digits) and ``verdicts_agree``."""
    fmpy_rows = {(s.get("scenario"), s.get("mode"), s.get("fmi"), s.get("coupling")): s for s in summaries
                 if s.get("tool") == "fmpy" and s.get("interface") == "cs"}
    for s in summaries:
        if s.get("tool") not in EXTERNAL:
            continue
        key = (s.get("scenario"), s.get("mode"), s.get("fmi"))
        ref = fmpy_rows.get(key + ("jacobi",)) or fmpy_rows.get(key + ("gauss-seidel",))
        if ref is None:
            continue
        s["engine_reference"] = {"label": ref["label"], "coupling": ref["coupling"]}
        s["verdicts_agree"] = all(s.get(k) == ref.get(k) for k in AGREEING_VERDICTS)
        if s.get("csv") and ref.get("csv"):
            names, a = _csv_columns(Path(out_dir) / s["csv"])
            names_ref, b = _csv_columns(Path(out_dir) / ref["csv"])
            cols = [i for i, n in enumerate(names) if n.startswith("plant.") or n.startswith("controller.B[")]
            rows = min(len(a), len(b))
            if names == names_ref and rows:
                s["engine_gap"] = float(np.max(np.abs(a[:rows, cols] - b[:rows, cols])))
