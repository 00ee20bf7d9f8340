"""Run scenario jobs (one scenario x mode x FMI version x interface each) in parallel
processes, each writing its CSV and plots; used by ``rise-cbf run`` and ``rise-cbf matrix``."""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Optional, Sequence

from .runner import progress_callback, run_in_processes
from .scenario_run import RunOptions


@dataclass(frozen=True)
class Job:
    """One run of the matrix.

    Attributes
    ----------
    scenario : str
    options : RunOptions
    """

    scenario: str
    options: RunOptions

    @property
    def label(self) -> str:
        o = self.options
        mode = o.mode or "default"
        solver = f"-{o.me_solver}" if o.interface == "me" else ""
        return f"{self.scenario}_{mode}_fmi{o.fmi}_{o.interface}{solver}"

    def steps(self) -> int:
        from plants.scenarios import SCENARIOS

        sc = SCENARIOS[self.scenario]
        return int(round((self.options.stop_time or sc.stop_time) / (self.options.step or sc.step)))


def run_job_to_files(slot: int, job: Job, fmus: dict, out_dir: str, csv_interval: float) -> dict:
    """Run one job, write ``<label>.csv``, ``<label>_states.png``, ``<label>_dtilde.png``."""
    from plants.plant_model import resolve_model
    from plants.scenarios import SCENARIOS
    from rise_cbf_filter.system import load_description

    from .report import plot_identification, plot_scenario, write_csv
    from .scenario_run import run_scenario, scenario_signals

    scenario = SCENARIOS[job.scenario]
    out = Path(out_dir)
    record, summary = run_scenario(scenario, fmus, job.options, progress=progress_callback(slot))
    summary["label"] = job.label
    if len(record.t) >= 3:
        system = load_description(scenario.description)
        model = resolve_model(scenario.plant_ref)
        sig = scenario_signals(system, model, record, {})
        step = job.options.step or scenario.step
        write_csv(record, out / f"{job.label}.csv", every=max(1, int(round(csv_interval / step))), signals=sig)
        summary["plots"] = [plot_scenario(record.t, sig["x"], sig["b"], model.state_names, summary,
                                          out / f"{job.label}_states.png").name,
                            plot_identification(record, summary, out / f"{job.label}_dtilde.png", signals=sig).name]
        summary["csv"] = f"{job.label}.csv"
    summary["fmu_log_tail"] = {k: v[-10:] for k, v in record.logs.items() if v}
    return summary


def build_job_fmus(jobs: Sequence[Job], fmu_dir: Path) -> dict:
    """{(scenario, fmi): {"controller": path, "plant": path}}, each built once."""
    from plants.scenarios import SCENARIOS

    from .scenario_run import build_scenario_fmus

    built = {}
    for job in jobs:
        key = (job.scenario, job.options.fmi)
        if key not in built:
            built[key] = {k: str(v) for k, v in
                          build_scenario_fmus(SCENARIOS[job.scenario], fmu_dir, job.options.fmi).items()}
    return built


def run_jobs(jobs: Sequence[Job], out_dir: Path, workers: Optional[int] = None, csv_interval: float = 0.01,
             show_progress: bool = True) -> list:
    """Build the FMUs once, then run every job in up to ``workers`` processes (spawned)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fmus = build_job_fmus(jobs, out_dir / "fmus")
    outcomes = run_in_processes(run_job_to_files, [(job, fmus[(job.scenario, job.options.fmi)], str(out_dir),
                                                    csv_interval) for job in jobs],
                                sum(j.steps() for j in jobs), workers, show_progress)
    summaries = []
    for job, (summary, error) in zip(jobs, outcomes):
        if error is not None:  # one failed run must not sink the matrix; report it
            summary = {"label": job.label, "scenario": job.scenario, "case": job.scenario, "mode": job.options.mode,
                       "fmi": job.options.fmi, "interface": job.options.interface, "completed": False,
                       "error": f"{type(error).__name__}: {error}", "options": asdict(job.options)}
        summaries.append(summary)
    return summaries
