"""System description of a swarm of N planar agents that swap places in an unknown wind (plant: :mod:`rise_cbf.plants.models.swarm`).

Known part
----------
x = (x1, y1, ..., xN, yN) (m), u = the agents' velocity commands (vx1, vy1, ...) (m/s):
p_i_dot = u_i + w(p_i), so f = 0, g = I (n = m = 2N). The wind w is unknown to the
controller; the RISE observer identifies d(x) = (w(p_1), ..., w(p_N)).

Barriers (r = N (N - 1) / 2 + 2 N)
-----------------------------------
* every pair i < j, in ``np.triu_indices`` order: B_ij = r0^2 - |p_i - p_j|^2 <= 0 (no two
  agents closer than r0; a pair at distance r0 touches);
* the arena, every coordinate: B = c^2 - L^2 <= 0 (|x_i|, |y_i| <= L).

grad B_ij has the four entries -+2 (p_i - p_j) and norm 2 sqrt(2) |p_i - p_j| >= 2 sqrt(2) r0
on S; an arena row has the one entry 2 c, of norm 2 L on its boundary: relative degree one.
The Jacobian is written with numpy's vectorized idioms (reshape, ``np.triu_indices``,
index arrays, in-place writes into a zero matrix), see :func:`describe`; the native backend
traces this form (docs/native_controller.md, "Vectorized descriptions").

Disturbance bound
-----------------
|w(p)| <= sqrt(0.04^2 + 0.03^2) = 0.05 m/s per agent, so ||d|| <= 0.05 sqrt(N) for the
swarm (0.224 m/s for N = 20); d_bar = 1.1 * 0.05 sqrt(N) (10 % margin: 0.246 for N = 20,
0.389 for N = 50).

Remark 7
--------
The robust term of a pair row is d_bar ||grad B_ij|| = 2 sqrt(2) d_bar |e| (e = p_i - p_j),
and the most a box |u_c| <= u_max can separate an axis-aligned pair is 2 u_max |e|: on the
boundary of a pair (B_ij = 0) K_UB needs u_max >= sqrt(2) d_bar (the pair alone), and a
chain of k agents packed at r0 along an axis against a wall needs
u_max >= d_bar (1 + sqrt(2) (k - 1)) (each link adds sqrt(2) d_bar to the speed of the
next). :func:`remark7_limits` gives both; :func:`check_configuration` refuses a
configuration that cannot be feasible (u_max < sqrt(2) d_bar, agents that start closer
than r0 or outside the arena) with the reason. The longest feasible chain is finite (k = 8 for N = 20: u_max = 3, d_bar = 0.246; k = 5 for
N = 50), so K_UB is empty on a part of S (a chain of k + 1 agents packed against a wall; with
the wind of (0.1, 0.08) m/s and u_max = 2, k = 2 and the build's Remark 7 search found such a
chain of three at the wall y = -5). Remark 7 therefore holds on the states the swarm visits,
which the run checks (:func:`rise_cbf.harness.runs.swarm_verdicts.remark7_along`), not on all of S.

Gains
-----
k_b = 4 1/s, alpha = 16, k_d = 2 (lambda = 1 1/s), beta = 0.4: along the solution
||d_dot|| <= (0.04 / 2) sqrt(N) |p_dot|_max.

Nominal law
-----------
Agent i starts on the circle of radius R = ``circle`` at angle 2 pi i / N and goes to the
antipodal point turned by ``twist`` (rad): u_nom_i = clip(k_p (goal_i - p_i), -v_nom, v_nom)
(cruise v_nom = 1 m/s per component; the filter may use up to u_max = 3 m/s).
Every straight path passes within R sin(twist / 2) of the centre: without the filter the
agents collide there.
"""
from pathlib import Path

import numpy as np

from rise_cbf.rise_cbf_filter.config import ConfigError, FilterConfig
from rise_cbf.rise_cbf_filter.system import SystemDescription

#: Agents (n = m = 2 AGENTS); rise_cbf.scenarios.swarm.write_swarm_description writes this file for another N.
AGENTS = 20
#: Speed bound per component, m/s (the filter's authority) and the nominal law's cruise speed per component.
U_MAX = 3.0
V_NOMINAL = 1.0
#: Wind amplitude bound per agent, m/s (the plant's sqrt(0.04^2 + 0.03^2)).
WIND_PER_AGENT = float(np.hypot(0.04, 0.03))
#: Default parameters: collision distance r0, arena half-width L, start circle R (m), gain k_p (1/s), twist (rad).
PARAMS = {"radius": 0.5, "arena": 5.0, "circle": 4.0, "k_p": 1.0, "twist": 0.1}


def config_for(agents: int) -> FilterConfig:
    """The gains (module docstring): d_bar = 1.1 |w|_max sqrt(N)."""
    return FilterConfig(alpha=16.0, k_d=2.0, beta=0.4, d_bar=round(1.1 * WIND_PER_AGENT * np.sqrt(agents), 3),
                        k_b=4.0, lipschitz_d=0.05 * np.sqrt(2.0), barrier_curvature=2.0 * np.sqrt(2.0))


def remark7_limits(d_bar: float, u_max: float = U_MAX) -> dict:
    """Remark 7's analytic limits (module docstring): ``pair_ok`` (u_max >= sqrt(2) d_bar) and
    ``longest_chain``, the most agents packed at r0 in a line against a wall for which
    K_UB is nonempty (0 when even a lone wall contact fails: u_max < d_bar)."""
    if u_max < d_bar:
        return {"pair_ok": False, "longest_chain": 0}
    return {"pair_ok": bool(u_max >= np.sqrt(2.0) * d_bar),
            "longest_chain": int(1 + np.floor((u_max - d_bar) / (np.sqrt(2.0) * d_bar) + 1e-12))}


def start_goal(agents: int, p: dict) -> tuple:
    """(start (N, 2), goal (N, 2)): the circle and its antipodes turned by ``twist``."""
    angle = 2.0 * np.pi * np.arange(agents) / agents
    start = p["circle"] * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    goal = p["circle"] * np.stack([np.cos(angle + np.pi + p["twist"]), np.sin(angle + np.pi + p["twist"])], axis=1)
    return start, goal


def check_configuration(agents: int, p: dict, d_bar: float, u_max: float = U_MAX) -> None:
    """Refuse a swarm configuration that cannot be feasible (Remark 7), with the reason.

    Raises
    ------
    ConfigError
        u_max < sqrt(2) d_bar (a touching axis-aligned pair cannot separate against the
        worst wind); start positions closer than r0 (neighbours on the circle) or outside
        the arena.
    """
    r0, arena, circle = p["radius"], p["arena"], p["circle"]
    if not remark7_limits(d_bar, u_max)["pair_ok"]:
        raise ConfigError("d_bar", d_bar, f"d_bar <= u_max / sqrt(2) = {u_max / np.sqrt(2.0):.4g} (Remark 7: "
                          f"a pair touching along an axis needs a relative speed 2 sqrt(2) d_bar, the box "
                          f"|u| <= {u_max:g} gives 2 u_max)")
    if circle >= arena:
        raise ConfigError("circle", circle, f"a start circle inside the arena (< arena = {arena:g})")
    chord = 2.0 * circle * np.sin(np.pi / agents)
    if chord < r0:
        raise ConfigError("circle", circle, f"a start circle on which {agents} agents are at least r0 = {r0:g} "
                          f"apart (>= {r0 / (2.0 * np.sin(np.pi / agents)):.4g}: neighbours start {chord:.4g} apart, "
                          "outside S)")


def describe(resources: Path) -> SystemDescription:
    """The controller's description of the N = :data:`AGENTS` swarm (see the module docstring).

    Parameters
    ----------
    resources : Path
        Folder of the description's data files (unused: it has none).

    Returns
    -------
    SystemDescription
        n = m = 2N states and inputs, r = N (N - 1) / 2 + 2N barriers, a built-in nominal law.
    """
    agents = AGENTS
    iu, ju = np.triu_indices(agents, 1)
    pairs = len(iu)
    rows = np.arange(pairs)
    config = config_for(agents)

    def barrier(t, x, p):
        pos = x.reshape(agents, 2)
        e = pos[iu] - pos[ju]
        return np.concatenate([p["radius"] ** 2 - np.sum(e * e, axis=1), x * x - p["arena"] ** 2])

    def jacobian(t, x, p):
        pos = x.reshape(agents, 2)
        e = pos[iu] - pos[ju]
        jac = np.zeros((pairs + 2 * agents, 2 * agents))
        jac[rows, 2 * iu] = -2.0 * e[:, 0]
        jac[rows, 2 * iu + 1] = -2.0 * e[:, 1]
        jac[rows, 2 * ju] = 2.0 * e[:, 0]
        jac[rows, 2 * ju + 1] = 2.0 * e[:, 1]
        jac[pairs:, :] = np.diag(2.0 * x)
        return jac

    def nominal(t, x, p):
        _, goal = start_goal(agents, p)
        return np.clip(p["k_p"] * (goal.ravel() - x), -V_NOMINAL, V_NOMINAL)

    def check_params(p):
        for key, value in p.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
                raise ConfigError(key, value, "a finite number")
        for key in ("radius", "arena", "circle", "k_p"):
            if p[key] <= 0:
                raise ConfigError(key, p[key], "a number > 0")
        check_configuration(agents, p, config.d_bar)

    states = tuple(f"{c}{i + 1}" for i in range(agents) for c in ("x", "y"))
    inputs = tuple(f"v{c}{i + 1}" for i in range(agents) for c in ("x", "y"))
    names = [f"pair {i + 1}-{j + 1} (r0^2 - |p{i + 1} - p{j + 1}|^2)" for i, j in zip(iu, ju)]
    names += [f"arena {s} (s^2 - L^2)" for s in states]
    units = {name: "m" for name in states}
    units.update({name: "m/s" for name in inputs})
    units.update({f"B[{k + 1}]": "m2" for k in range(len(names))})
    units.update(radius="m", arena="m", circle="m", k_p="1/s", twist="rad")
    half = PARAMS["arena"]
    return SystemDescription(
        name=f"Swarm{agents}", n=2 * agents, m=2 * agents, barrier=barrier, barrier_jacobian=jacobian, config=config,
        input_lower=(-U_MAX,) * (2 * agents), input_upper=(U_MAX,) * (2 * agents), nominal=nominal,
        params=dict(PARAMS), check_params=check_params, sample_lower=(-half,) * (2 * agents),
        sample_upper=(half,) * (2 * agents), state_names=states, input_names=inputs, barrier_names=names,
        units=units, ranges={"radius": "> 0", "arena": "> 0", "circle": "> 0", "k_p": "> 0"},
        description=f"Swarm of {agents} agents: RISE observer of the wind + CBF-QP collision avoidance",
    )
