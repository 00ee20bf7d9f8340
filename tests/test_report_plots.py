"""The run reports' plots and table: B(t) with the max-B point, the trajectory with the
max-B state, identification titles that say why, states by unit, u against u_nom, the
x-y plane with the boundary of S, max B to 4 significant digits and no beta without an
observer. Two short real runs, and the pure helpers on synthetic arrays."""
import json
import re

import numpy as np
import pytest

from rise_cbf.harness.cli import main
from rise_cbf.harness.engines.master import Record
from rise_cbf.harness.runs.plot_barrier import max_barrier_point, zoom_window
from rise_cbf.harness.runs.plot_identification import draw_identification, envelope_label, identification_reasons, \
    identification_title, level_labels
from rise_cbf.harness.runs.plot_states import common_unit, group_by_unit
from rise_cbf.harness.runs.plot_style import curve_in_view, fmt_barrier, legend_in_view, peak_decimate, pyplot
from rise_cbf.harness.runs.plot_xy import barrier_grid
from rise_cbf.harness.runs.report import verdict_table

MAX_B = re.compile(r"^[+-]\d\.\d{3}e[+-]\d\d$")  # 4 significant digits: +5.888e-04


def _image(path):
    """(bytes, (height, width, channels)) of a written PNG."""
    plt = pyplot()
    return path.stat().st_size, plt.imread(str(path)).shape


def _table_cells(table: str, row: int) -> dict:
    """{column: cell} of one row of a verdict table (columns are separated by 2+ spaces)."""
    lines = table.splitlines()
    header = re.split(r"\s{2,}", lines[0].strip())
    cells = re.split(r"\s{2,}", lines[2 + row].strip())
    assert len(header) == len(cells), (header, cells)
    return dict(zip(header, cells))


@pytest.fixture(scope="module")
def robot_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("robot")
    assert main(["run", "robot", "--stop-time", "1", "--out", str(out), "--no-progress"]) == 0
    return out, json.loads((out / "summary.json").read_text())[0]


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    assert main(["paper", "--cases", "dnn-only", "--stop-time", "2", "--out", str(out), "--no-progress",
                 "--workers", "1"]) == 0
    return out, json.loads((out / "summary.json").read_text())[0]


# --- the real runs ------------------------------------------------------------------------

def test_a_run_writes_states_dtilde_barrier_and_xy_named_in_the_summary(robot_run):
    out, s = robot_run
    label = s["label"]
    assert s["plots"] == [f"{label}_states.png", f"{label}_dtilde.png", f"{label}_barrier.png", f"{label}_xy.png"]
    for name in s["plots"]:
        size, shape = _image(out / name)
        assert size > 20_000, name                          # not an empty canvas
        assert shape[0] >= 500 and shape[1] >= 900, (name, shape)   # dpi 120 x about (8, 5) inches or more
    # the states plot has one axis per unit + barriers + inputs: taller than one of two axes
    assert _image(out / f"{label}_states.png")[1][0] > _image(out / f"{label}_barrier.png")[1][0]


def test_the_paper_case_writes_trajectory_dtilde_and_barrier_but_no_xy(paper_run):
    out, s = paper_run
    assert s["plots"] == ["dnn-only_trajectory.png", "dnn-only_dtilde.png", "dnn-only_barrier.png"]
    assert not (out / "dnn-only_xy.png").exists()
    for name in s["plots"]:
        size, shape = _image(out / name)
        assert size > 20_000 and shape[0] >= 500, (name, size, shape)


def test_the_table_prints_max_b_to_4_digits_and_no_beta_without_an_observer(paper_run, robot_run):
    _, dnn_only = paper_run
    _, robot = robot_run
    assert dnn_only["mode"] == "model" and robot["mode"] == "rise"
    table = verdict_table([dnn_only, robot])
    row = _table_cells(table, 0)
    assert MAX_B.match(row["max B"]), row["max B"]
    assert float(row["max B"]) == pytest.approx(dnn_only["max_barrier"], rel=1e-3)
    assert row["beta"] == "n/a"                           # no observer: its gain means nothing
    observed = _table_cells(table, 1)                     # negative control: the observer's beta is shown
    assert observed["beta"] == format(robot["beta"], ".3g") and MAX_B.match(observed["max B"])


def test_the_table_keeps_the_digits_of_a_small_margin():
    rows = [{"case": "a", "mode": "rise", "beta": 1.5, "max_barrier": 5.888123e-4},
            {"case": "b", "mode": "robust", "beta": 6.0, "max_barrier": -0.2}]
    table = verdict_table(rows)
    assert _table_cells(table, 0)["max B"] == "+5.888e-04" and _table_cells(table, 0)["beta"] == "1.5"
    assert _table_cells(table, 1)["max B"] == "-2.000e-01" and _table_cells(table, 1)["beta"] == "n/a"


# --- pure helpers -------------------------------------------------------------------------

def test_states_are_grouped_by_unit_in_order_of_appearance():
    units = {"v": "m/s", "z": "m", "w": "m/s", "B[1]": "m"}
    assert group_by_unit(["v", "z", "w"], units) == [("m/s", [0, 2]), ("m", [1])]
    assert group_by_unit(["x[1]", "x[2]"], {}) == [(None, [0, 1])]        # no units: one axis
    assert group_by_unit(["p", "q"], {"p": "m"}) == [("m", [0]), (None, [1])]
    assert common_unit(["v", "w"], units) == "m/s" and common_unit(["v", "z"], units) is None


def test_a_curve_out_of_the_axes_limits_is_not_in_view():
    x = np.linspace(0, 1, 50)
    assert curve_in_view(x, np.full(50, 0.5), (0, 1), (0, 1))
    assert not curve_in_view(x, np.full(50, 1e-12), (0, 1), (1e-4, 10))   # below the view
    assert not curve_in_view(x + 5, np.full(50, 0.5), (0, 1), (0, 1))     # beside it
    assert curve_in_view([0, 1], [-1, 2], (0, 1), (0, 1))                 # crosses it between samples


def test_the_legend_names_only_what_is_in_view():
    plt = pyplot()
    fig, ax = plt.subplots()
    x = np.linspace(0, 1, 20)
    ax.semilogy(x, np.full(20, 0.5), label="in view")
    ax.semilogy(x, np.full(20, 1e-12), label="below")
    ax.axhline(0.01, label="level in view")
    ax.axhline(1e3, label="level above")
    ax.set_ylim(1e-4, 10)
    legend = legend_in_view(ax)
    assert [t.get_text() for t in legend.get_texts()] == ["in view", "level in view"]
    plt.close(fig)


def _identification_case(identified: bool, x_tilde_zero: bool):
    t = np.linspace(0, 5, 2001)
    d_tilde = np.column_stack([0.4 * np.exp(-1.2 * t) + (0.003 if identified else 0.11), np.zeros_like(t)])
    x_tilde = np.zeros_like(t) if x_tilde_zero else 0.02 * np.exp(-t)
    floor = float(np.max(np.linalg.norm(d_tilde, axis=1)[1500:]))
    summary = {"case": "synthetic", "mode": "rise", "identification_basis": "ground truth", "rate": 1.0,
               "dtilde0": float(np.linalg.norm(d_tilde[0])), "dtilde_floor": floor, "tolerance": 0.01,
               "envelope_rtol": 0.01, "worst_envelope_ratio": 1.0, "envelope_holds": True,
               "settle_time": 1.2 if identified else None, "identified": identified, "d_ub_floor": 0.01}
    record = Record(t, ["controller.d_ub"], np.maximum(0.4 * np.exp(-t), 0.01)[:, None])
    return record, summary, {"d_tilde": d_tilde, "x_tilde_norm": x_tilde}


def test_the_title_says_why_a_case_is_not_identified_and_nothing_when_it_is():
    _, not_identified, _ = _identification_case(False, False)
    assert identification_reasons(not_identified) == ["floor 0.11 > 0.01"]
    assert "NOT identified: floor 0.11 > 0.01" in identification_title(not_identified)
    _, identified, _ = _identification_case(True, False)                # negative control
    assert identification_reasons(identified) == []
    assert "NOT" not in identification_title(identified) and "identified" in identification_title(identified)
    no_observer = {**not_identified, "mode": "model", "envelope_holds": False, "worst_envelope_ratio": 7.06}
    assert identification_reasons(no_observer) == ["no observer (mode model)", "envelope ratio 7.06 > 1.01",
                                                   "floor 0.11 > 0.01"]
    measured = {"case": "m", "mode": "rise", "identification_basis": "measured", "identified": False,
                "tolerance": 0.01, "envelope_rtol": 0.01, "xtilde_worst_ratio": 0.5, "xtilde_bound_met": True,
                "d_residual_floor": 0.004, "d_residual_settle_time": None}
    assert identification_reasons(measured) == ["residual does not settle below 0.01"]


def test_the_envelope_legend_names_lambda_and_its_value():
    text = envelope_label(3.0, measured=False)
    assert "||d_tilde(0)|| exp(-lambda t)" in text and "lambda = 3" in text and "exp(-3 t)" not in text
    assert "exp(-1 t)" not in envelope_label(1.0, measured=True)


def test_equal_and_close_levels_get_labels_that_do_not_overlap():
    merged = level_labels([("floor", 0.006), ("d_UB floor", 0.01), ("tolerance", 0.01)])
    assert [text for text, _, _ in merged] == ["d_UB floor = tolerance = 0.01", "floor = 0.006"]
    assert [va for _, _, va in merged] == ["bottom", "top"]          # 0.01 over its line, 0.006 under
    apart = level_labels([("floor", 0.67), ("tolerance", 0.01)])     # far apart: both over their lines
    assert [va for _, _, va in apart] == ["bottom", "bottom"]


def test_the_identification_plot_leaves_out_of_range_curves_out_of_its_legend():
    plt = pyplot()
    for x_tilde_zero in (True, False):
        record, summary, signals = _identification_case(True, x_tilde_zero)
        fig, ax = plt.subplots()
        legend = draw_identification(ax, record, summary, signals)
        names = [t.get_text() for t in legend.get_texts()]
        assert any("exp(-lambda t), lambda = 1" in n for n in names)
        # ||x_tilde|| = 0 is drawn at 1e-12, out of the axes: no legend entry (and one when it is in view)
        assert any("x_tilde" in n for n in names) is (not x_tilde_zero), names
        texts = [t.get_text() for t in ax.texts]
        assert "d_UB floor = tolerance = 0.01" in texts               # equal levels: one label naming both
        plt.close(fig)


def test_the_max_b_point_and_its_zoom_window():
    t = np.linspace(0, 10, 1001)
    b = np.column_stack([-1 + 0.1 * t, 5.888e-4 * np.exp(-((t - 4) ** 2) * 50) - 1e-3 * (t - 4) ** 2])
    k, i, value = max_barrier_point(t, b)
    assert (k, i) == (400, 1) and value == pytest.approx(5.888e-4)
    (t0, t1), (y0, y1) = zoom_window(t, np.max(b, axis=1), k)
    assert t0 < t[k] < t1 and y0 < 0.0 < value < y1                  # the point and the zero line in the inset
    assert y1 - y0 < 0.1                                               # zoomed: far narrower than the full range


def test_peak_decimation_keeps_the_peak():
    t = np.arange(100_001) * 1e-4
    y = np.zeros_like(t)
    y[54_321] = 1.0
    td, yd = peak_decimate(t, y, 1000)
    assert len(td) <= 1002 and yd.max() == 1.0


def test_the_boundary_grid_is_the_zero_contour_of_max_b():
    X1, X2, M = barrier_grid(lambda x: np.array([1.0 - x[0] ** 2 - x[1] ** 2, x[0] - 5.0]), (-2, 2), (-2, 2), n=41)
    assert M[20, 20] == pytest.approx(1.0)              # inside the disc: unsafe
    assert M[0, 0] < 0 and M.shape == (41, 41)           # a corner: safe


def test_fmt_barrier():
    assert fmt_barrier(5.888123e-4) == "+5.888e-04" and fmt_barrier(None) == "n/a"
