"""Remark 7 by a worst-case search (issue 10, item 5): designs whose infeasible region lies
between the random samples are refused at the defaults; the library's feasible designs pass.

The random-only check is the search with :data:`RANDOM_ONLY` (stage 1 alone, the same
samples and seed as the full check): it is what validate_description did before.
"""
import re
from pathlib import Path

import numpy as np
import pytest

from rise_cbf.harness.cli import main
from rise_cbf.rise_cbf_filter.config import FilterConfig
from rise_cbf.rise_cbf_filter.feasibility import (DEFAULT_SEARCH, RANDOM_ONLY, FeasibilityError, Remark7Margin, SearchSettings,
                                         margin_upper_bound, search_worst_margin, uniform_margin)
from rise_cbf.rise_cbf_filter.system import (DescriptionError, SystemDescription, load_description, sample_safe_set,
                                    validate_description)

ROOT = Path(__file__).resolve().parents[1]
TANK = ROOT / "examples" / "tank_level.py"
#: The library's descriptions but the swarm's (n = 40: 27 s of search here); tests/test_swarm.py
#: checks Remark 7 on it (its refusals with the reason, and the margin along a run).
LIBRARY = sorted(p for p in (ROOT / "scenarios" / "descriptions").glob("*.py") if p.name not in ("__init__.py", "swarm.py"))

#: Sample counts of the defaults: rise-cbf build (300), validate_description (500).
DEFAULT_COUNTS = (300, 500)

#: found_by as the search writes it.
_STAGE_1_2 = r"(random sample \d+ of \d+|boundary point \d+ of \d+ \([^)]*\))"
FOUND_BY = re.compile(rf"({_STAGE_1_2}|local search \(Nelder-Mead\) from {_STAGE_1_2})(, refined by pattern search)?")


def _refusal(system, **kwargs):
    """(margin, point, found_by) parsed from the DescriptionError of a refused design."""
    with pytest.raises(DescriptionError) as info:
        validate_description(system, **kwargs)
    text = str(info.value)
    match = re.search(r"K_UB\(x\) is empty at x = \[([^\]]*)\] \(best uniform margin (\S+), found by (.*); "
                      r"(\d+) points searched\)", text)
    assert match, text
    point = np.array([float(v) for v in match.group(1).split(",")])
    return float(match.group(2)), point, match.group(3)


def _margin_of(system, **kwargs):
    """The reported margin, whether the design passes or is refused."""
    try:
        return validate_description(system, **kwargs).feasibility_margin
    except DescriptionError as err:
        return float(re.search(r"best uniform margin (\S+),", str(err)).group(1))


# --- (a) a narrow jet onto a keep-out disc ----------------------------------------------
#: Jet: strength A (m/s), width W (m), where it hits the unit disc (angle, rad).
JET_A, JET_W, JET_ANGLE = 1.5, 0.03, 0.7
JET_U_MAX, JET_D_BAR, JET_K_B = 1.0, 0.3, 1.0


def jet_description(angle=JET_ANGLE, width=JET_W):
    """A planar robot (xdot = f(x) + u, |u_i| <= 1) outside the unit disc, B = 1 - ||p||^2,
    with a known narrow jet f(p) = -A exp(-||p - c||^2 / W^2) c pushing onto the disc at
    c = (cos angle, sin angle). Far from c, K_UB is met with margin >= 1.4; near c the jet
    beats the input and the margin drops to -0.78: a region about 0.04 m across."""
    centre = np.array([np.cos(angle), np.sin(angle)])

    def drift(t, x, p):
        return -JET_A * np.exp(-np.sum((x - centre) ** 2) / width ** 2) * centre

    return SystemDescription(
        name="Jet", n=2, m=2, barrier=lambda t, x, p: np.array([1.0 - x @ x]),
        barrier_jacobian=lambda t, x, p: np.atleast_2d(-2.0 * x), drift=drift,
        config=FilterConfig(d_bar=JET_D_BAR, k_b=JET_K_B), input_lower=(-JET_U_MAX,) * 2, input_upper=(JET_U_MAX,) * 2,
        sample_lower=(-3.0, -3.0), sample_upper=(3.0, 3.0))


def jet_margin(x, angle=JET_ANGLE, width=JET_W):
    """Closed form of the uniform margin (one row, box inputs): k_b |B| - grad B^T f
    - d_bar ||grad B|| + u_max ||grad B||_1."""
    centre = np.array([np.cos(angle), np.sin(angle)])
    jet = JET_A * np.exp(-np.sum((x - centre) ** 2) / width ** 2)
    return (JET_K_B * (x @ x - 1.0) - 2.0 * jet * (x @ centre) - 2.0 * JET_D_BAR * np.linalg.norm(x)
            + 2.0 * JET_U_MAX * np.abs(x).sum())


@pytest.mark.parametrize("n_samples", DEFAULT_COUNTS)
def test_jet_between_the_samples_passes_random_sampling_only(n_samples):
    report = validate_description(jet_description(), n_samples=n_samples, search=RANDOM_ONLY)
    assert report.feasibility_margin > 1.0          # sampling alone sees a comfortable margin
    assert report.found_by.startswith("random sample")
    samples = sample_safe_set(jet_description(), {}, n_samples)
    assert min(jet_margin(x) for x in samples) > 1.0  # no sample falls in the bad region


@pytest.mark.parametrize("n_samples", DEFAULT_COUNTS)
def test_jet_is_refused_at_the_defaults_naming_a_point_in_the_bad_region(n_samples):
    margin, point, found_by = _refusal(jet_description(), n_samples=n_samples)
    centre = np.array([np.cos(JET_ANGLE), np.sin(JET_ANGLE)])
    assert margin < -0.7
    assert np.linalg.norm(point - centre) < 0.02             # at the jet, on the disc
    assert jet_margin(point) < 0.0 and jet_margin(point) == pytest.approx(margin, abs=1e-3)
    assert not found_by.startswith("random sample"), found_by
    assert FOUND_BY.fullmatch(found_by), found_by


def test_jet_search_reports_every_stage_with_the_same_samples():
    system = jet_description()
    samples = sample_safe_set(system, {}, 300)

    def data(x):
        return (system.jacobian(x, {}), system.barrier_value(x, {}), system.known_drift(0.0, x, {}),
                system.gain(0.0, x, {}), None, None)

    margin = Remark7Margin(data, JET_K_B, JET_D_BAR, system.input_lower, system.input_upper)
    found = search_worst_margin(margin, lambda x: system.barrier_value(x, {}), system.sample_lower,
                                system.sample_upper, samples, screen=margin.upper_bound)
    assert found.random_margin > 1.0 and found.margin < -0.7
    assert set(found.stage_margins) == {"random", "boundary", "local", "refinement"}
    assert found.stage_margins["random"] == found.random_margin
    assert found.n_screened > 100 and found.n_evaluated > len(samples)
    again = search_worst_margin(margin, lambda x: system.barrier_value(x, {}), system.sample_lower,
                                system.sample_upper, samples, screen=margin.upper_bound)
    assert again.margin == found.margin and np.array_equal(again.point, found.point)   # seeded
    assert again.found_by == found.found_by


# --- (b) a 3-state vehicle like the report's --------------------------------------------
VEHICLE_D_BAR, VEHICLE_K_B, VEHICLE_V_MAX = 0.1, 2.0, 1.0


def unicycle_description():
    """p1' = v cos(th), p2' = v sin(th), th' = w (g depends on th); |v| <= 1, |w| <= 2;
    B = (1 - ||p||^2, p2 - 1.5): a unit disc keep-out and a half-space, on the position.

    grad B_i^T g = (-2 p . h(th), 0) for the disc: moving along the tangent (heading
    perpendicular to p) the input cannot act, so K_UB(x) is empty on a thin shell
    k_b |B_1| / (2 ||p||) + v_max |cos(angle(p, h))| < d_bar: worst -d_bar ||grad B_1|| = -0.2
    on the disc with a tangent heading (and -0.1 along the wall, heading parallel to it)."""
    def barrier(t, x, p):
        return np.array([1.0 - x[0] ** 2 - x[1] ** 2, x[1] - 1.5])

    def jacobian(t, x, p):
        return np.array([[-2.0 * x[0], -2.0 * x[1], 0.0], [0.0, 1.0, 0.0]])

    def gain(t, x, p):
        return np.array([[np.cos(x[2]), 0.0], [np.sin(x[2]), 0.0], [0.0, 1.0]])

    return SystemDescription(
        name="Unicycle", n=3, m=2, barrier=barrier, barrier_jacobian=jacobian, input_gain=gain,
        config=FilterConfig(d_bar=VEHICLE_D_BAR, k_b=VEHICLE_K_B), input_lower=(-VEHICLE_V_MAX, -2.0),
        input_upper=(VEHICLE_V_MAX, 2.0), sample_lower=(-2.5, -2.5, -np.pi), sample_upper=(2.5, 1.5, np.pi),
        state_names=("p1", "p2", "theta"), input_names=("v", "w"))


def look_ahead_description(gap=0.35, ell=0.2):
    """The same unicycle with look-ahead barriers on q = p + ell h(th) (both inputs act):
    B = (1 - ||q||^2, q2 - (1 + gap)). Each row alone can always be met, but in the gap
    between the disc's top and the wall they ask for opposite q2' and the uniform margin
    is -0.075: infeasible only by the coupling of the rows."""
    y_max = 1.0 + gap

    def look(x):
        return x[0] + ell * np.cos(x[2]), x[1] + ell * np.sin(x[2])

    def barrier(t, x, p):
        q1, q2 = look(x)
        return np.array([1.0 - q1 * q1 - q2 * q2, q2 - y_max])

    def jacobian(t, x, p):
        q1, q2 = look(x)
        c, s = np.cos(x[2]), np.sin(x[2])
        return np.array([[-2.0 * q1, -2.0 * q2, -2.0 * ell * (-q1 * s + q2 * c)], [0.0, 1.0, ell * c]])

    def gain(t, x, p):
        return np.array([[np.cos(x[2]), 0.0], [np.sin(x[2]), 0.0], [0.0, 1.0]])

    return SystemDescription(
        name="LookAhead", n=3, m=2, barrier=barrier, barrier_jacobian=jacobian, input_gain=gain,
        config=FilterConfig(d_bar=0.2, k_b=1.0), input_lower=(-4.0, -10.0), input_upper=(4.0, 10.0),
        sample_lower=(-2.5, -2.5, -np.pi), sample_upper=(2.5, y_max + ell, np.pi))


def test_vehicle_passes_random_sampling_at_300_and_1000_samples():
    """As in the report: 300 and 1000 random samples see a positive margin."""
    for n_samples in (300, 500, 1000):
        assert validate_description(unicycle_description(), n_samples=n_samples, search=RANDOM_ONLY) \
            .feasibility_margin > 0.0


@pytest.mark.parametrize("n_samples", (100,) + DEFAULT_COUNTS)
def test_vehicle_is_refused_at_the_defaults(n_samples):
    margin, point, found_by = _refusal(unicycle_description(), n_samples=n_samples)
    assert margin == pytest.approx(-2.0 * VEHICLE_D_BAR, abs=2e-3)     # -d_bar ||grad B_1|| on the disc
    p, heading = point[:2], np.array([np.cos(point[2]), np.sin(point[2])])
    assert np.linalg.norm(p) == pytest.approx(1.0, abs=1e-3)             # on the disc (B[1] = 0)
    assert abs(p @ heading) < 1e-2                                       # a tangent heading
    assert FOUND_BY.fullmatch(found_by), found_by


def test_vehicle_refused_for_other_seeds_too():
    for seed in (1, 2, 3):
        assert _margin_of(unicycle_description(), n_samples=300, seed=seed) < -0.19


def test_coupled_rows_refused_where_each_row_alone_is_feasible():
    system = look_ahead_description()
    assert validate_description(system, n_samples=100, search=RANDOM_ONLY).feasibility_margin > 0.3
    for n_samples in (100, 300):
        margin, point, found_by = _refusal(system, n_samples=n_samples)
        assert margin < -0.05, found_by
        b = system.barrier_value(point, {})   # (the message rounds the point to 6 digits)
        assert b[1] > -0.05 and np.all(b <= 1e-4) and b[0] < -0.5       # at the wall, above the disc
        cfg = system.config
        bound = margin_upper_bound(system.jacobian(point, {}), b, np.zeros(3), system.gain(0.0, point, {}), cfg.k_b,
                                   cfg.d_bar, system.input_lower, system.input_upper)
        assert bound > 0.0             # the per-row screen is satisfied: only the LP sees the conflict


# --- (c) negative controls --------------------------------------------------------------
@pytest.mark.parametrize("path", LIBRARY + [TANK], ids=lambda p: p.stem)
def test_feasible_library_descriptions_still_pass(path):
    system = load_description(path)
    full = validate_description(system, n_samples=300)
    random_only = validate_description(system, n_samples=300, search=RANDOM_ONLY)
    assert full.feasibility_margin >= 0.0, f"{path.name}: {full.feasibility_margin} found by {full.found_by}"
    assert full.feasibility_margin <= random_only.feasibility_margin    # the search only adds points
    assert full.n_samples == random_only.n_samples == 300
    # the budget: samples + 32 n boundary LPs + 4 local searches of 20 + 10 n + 20 + 10 n refinement
    n = system.n
    assert random_only.n_feasibility_points == 300
    assert full.n_feasibility_points <= 300 + 32 * n + 4 * (20 + 10 * n) + 20 + 10 * n
    assert FOUND_BY.fullmatch(full.found_by), full.found_by


def test_tank_fill_only_is_still_refused_at_the_top_mark():
    system = load_description(TANK)
    system.input_lower = np.array([0.0])
    margin, point, found_by = _refusal(system, n_samples=300)
    assert point == pytest.approx([2.0], abs=1e-6)                  # h = h_max, where B[1] = 0
    assert margin == pytest.approx(-system.config.d_bar, abs=1e-4)  # u = 0 at best: -d_bar (4 digits)
    assert "B[1] = 0" in found_by
    random_margin = _margin_of(system, n_samples=300, search=RANDOM_ONLY)
    assert random_margin < 0.0 and margin < random_margin           # refused either way, the search goes to B = 0


# --- (d) how the worst point was found ---------------------------------------------------
def test_report_and_cli_name_how_the_worst_point_was_found(tmp_path, capsys):
    report = validate_description(load_description(TANK), n_samples=100)
    assert report.found_by and FOUND_BY.fullmatch(report.found_by)
    assert report.n_feasibility_points > report.n_samples
    assert main(["build", "--system", str(TANK), "--out", str(tmp_path), "--samples", "100"]) == 0
    line = capsys.readouterr().out.splitlines()[0]
    assert re.search(r"Remark 7 margin 0\.217\d* \(worst at \[(0\.5|2)\], found by boundary point \d+ of \d+ "
                     r"\(B\[\d\] = 0, sample-box face level = (lower|upper)\); \d+ points searched\)", line), line


# --- the pieces -------------------------------------------------------------------------
def test_uniform_margin_matches_closed_forms():
    # one row, box inputs: s = rhs + u_max ||J g||_1
    jac, b, f, g = np.array([[1.0, -2.0]]), np.array([-0.5]), np.array([0.3, 0.1]), np.eye(2)
    rhs = 2.0 * 0.5 - (0.3 - 0.2) - 0.4 * np.sqrt(5.0)
    assert uniform_margin(jac, b, f, g, 2.0, 0.4, -np.ones(2), np.ones(2)) == pytest.approx(rhs + 3.0)
    assert margin_upper_bound(jac, b, f, g, 2.0, 0.4, -np.ones(2), np.ones(2)) == pytest.approx(rhs + 3.0)
    # dB/dt of a moving barrier enters the row
    assert uniform_margin(jac, b, f, g, 2.0, 0.4, -np.ones(2), np.ones(2), b_dot=[0.25]) == pytest.approx(rhs + 2.75)
    # unbounded inputs: the cap
    assert uniform_margin(jac, b, f, g, 2.0, 0.4, np.full(2, -np.inf), np.full(2, np.inf)) == 1e6
    # Psi(x) empty (the row u1 <= -1 against the box |u1| <= 0.5): -inf
    rows = (np.array([[1.0, 0.0]]), np.array([-1.0]))
    assert uniform_margin(jac, b, f, g, 2.0, 0.4, -0.5 * np.ones(2), 0.5 * np.ones(2), rows=rows) == -np.inf


def test_upper_bound_bounds_the_lp_margin():
    rng = np.random.default_rng(5)
    for _ in range(50):
        jac, b = rng.normal(size=(3, 2)), -rng.uniform(0, 1, 3)
        f, g = rng.normal(size=2), rng.normal(size=(2, 2))
        lo, hi = -rng.uniform(0.1, 2, 2), rng.uniform(0.1, 2, 2)
        lp = uniform_margin(jac, b, f, g, 1.5, 0.3, lo, hi)
        assert margin_upper_bound(jac, b, f, g, 1.5, 0.3, lo, hi) >= lp - 1e-9


def test_an_empty_input_set_stops_the_search_at_once():
    calls = []

    def margin(x):
        calls.append(x)
        return -np.inf if x[0] > 0.5 else 1.0

    samples = np.array([[0.1], [0.9], [0.3]])
    found = search_worst_margin(margin, lambda x: np.array([x[0] - 1.0]), [0.0], [1.0], samples)
    assert found.margin == -np.inf and found.found_by == "random sample 2 of 3" and len(calls) == 2


@pytest.mark.parametrize("kwargs, message", [
    (dict(n_boundary=-1), "SearchSettings.n_boundary: got -1, expected None or an integer >= 0"),
    (dict(n_starts=1.5), "SearchSettings.n_starts: got 1.5, expected an integer >= 0"),
    (dict(initial_step=2.0), "SearchSettings.initial_step: got 2.0, expected a number in (0, 1)"),
])
def test_search_settings_are_checked(kwargs, message):
    with pytest.raises(FeasibilityError) as info:
        SearchSettings(**kwargs)
    assert message in str(info.value)


def test_search_arguments_are_checked():
    with pytest.raises(FeasibilityError, match=r"samples: got shape \(3,\), expected \(N, 2\)"):
        search_worst_margin(lambda x: 1.0, lambda x: np.zeros(1), [0, 0], [1, 1], np.zeros(3))
    with pytest.raises(FeasibilityError, match="sample box: got lower"):
        search_worst_margin(lambda x: 1.0, lambda x: np.zeros(1), [0, 1], [1, 1], np.zeros((1, 2)))
    assert DEFAULT_SEARCH == SearchSettings()
