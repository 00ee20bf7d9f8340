"""The swarm scenario for any number of agents: its description file and its :class:`~rise_cbf.scenarios.scenario.Scenario`.

The library's ``swarm`` scenario has 20 agents (``scenarios/descriptions/swarm.py``, its
``AGENTS``). The number of agents fixes the FMU's dimensions (n = m = 2N,
r = N (N - 1) / 2 + 2N), so another N is another description file:
:func:`write_swarm_description` writes it (the library file with ``AGENTS = N``; the file
is self-contained, as a controller FMU bundles it) and :func:`swarm_scenario` names it
with the N-agent plant ``rise_cbf.plants.models.swarm:SWARM_PLANT_<N>``.
"""
from __future__ import annotations

from pathlib import Path

from rise_cbf.plants.models.swarm import DEFAULT_AGENTS, MAX_AGENTS, start_positions
from rise_cbf.scenarios.scenario import DESCRIPTIONS_DIR, Scenario

#: The library's swarm description (N = DEFAULT_AGENTS).
SWARM_DESCRIPTION = DESCRIPTIONS_DIR / "swarm.py"
#: Horizon (s) and step (s) of the swarm scenario.
SWARM_STOP_TIME = 12.0
SWARM_STEP = 1e-3
_LINE = f"AGENTS = {DEFAULT_AGENTS}\n"


def _check_agents(agents) -> int:
    if isinstance(agents, bool) or not isinstance(agents, int) or not 2 <= agents <= MAX_AGENTS:
        raise ValueError(f"agents: got {agents!r}, expected an integer in 2 .. {MAX_AGENTS}")
    return agents


def write_swarm_description(agents: int, folder: Path) -> Path:
    """Write the N-agent swarm description to ``folder/swarm_<N>.py`` and return its path
    (the library's file for N = :data:`~rise_cbf.plants.models.swarm.DEFAULT_AGENTS`)."""
    agents = _check_agents(agents)
    if agents == DEFAULT_AGENTS:
        return SWARM_DESCRIPTION
    text = SWARM_DESCRIPTION.read_text()
    if text.count(_LINE) != 1:
        raise RuntimeError(f"{SWARM_DESCRIPTION}: expected exactly one line {_LINE.strip()!r} to set N")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"swarm_{agents}.py"
    path.write_text(text.replace(_LINE, f"AGENTS = {agents}\n"))
    return path


def swarm_scenario(agents: int = DEFAULT_AGENTS, folder: Path | None = None, stop_time: float = SWARM_STOP_TIME,
                   step: float = SWARM_STEP) -> Scenario:
    """The swarm scenario with N agents (its description written into ``folder`` unless N is
    the library's).

    Raises
    ------
    ValueError
        N out of range, or another N without ``folder``.
    """
    agents = _check_agents(agents)
    if agents != DEFAULT_AGENTS and folder is None:
        raise ValueError(f"folder: got None for {agents} agents, expected a folder to write the description into")
    description = write_swarm_description(agents, folder) if agents != DEFAULT_AGENTS else SWARM_DESCRIPTION
    ref = "rise_cbf.plants.models.swarm:SWARM_PLANT" + ("" if agents == DEFAULT_AGENTS else f"_{agents}")
    return Scenario(
        name="swarm", plant_ref=ref, description=description, stop_time=stop_time, step=step,
        x0=tuple(float(v) for v in start_positions(agents, 4.0).ravel()),
        summary=f"{agents} planar agents in an unknown wind swap places across a circle: pairwise collision "
                "barriers r0^2 - |p_i - p_j|^2 and an arena box",
        negative_controls={"robust": {"mode": "robust"}}, kind="swarm",
    )
