"""Units and allowed ranges of every FMU we build: in the model description, on the documentation
page, enforced by the FMUs, and still loadable by fmpy and libcosim.

The FMUs are the session's (tests/conftest.py: ``fmus``, the paper's controller, generic
plant (FMI 2) and tracker; ``scenario_fmus``, every library scenario in FMI 2 and FMI 3), not built again.
"""
import html
import math
import re
import zipfile

import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from rise_cbf.fmi_units import Interval, UnitError, parse_unit, per_second
from rise_cbf.harness.build.documentation import allowed_range, documentation_html
from rise_cbf.harness.build.model_annotations import GAIN_RANGES, annotate_model_description, controller_annotations, unit_problems
from rise_cbf.harness.fmi.errors import FmuCallError
from rise_cbf.harness.fmi.fmi3_instance import Fmu3Instance
from rise_cbf.plants.fmu.core import PlantCore
from rise_cbf.plants.plant_model import PlantModel
from rise_cbf.scenarios.scenario import DESCRIPTIONS_DIR
from rise_cbf.scenarios.library import SCENARIOS
from rise_cbf.rise_cbf_filter.config import ConfigError, FilterConfig
from rise_cbf.rise_cbf_filter.system import DescriptionError, SystemDescription, load_description, validate_description

NAMES = list(SCENARIOS)
REAL = ("Real", "Float64")

#: Real variables of the controllers that have no unit, and why: the QP's residual and slack mix
#: constraint rows of different units; beta, d_bar, d_ub_floor, d_ub and x_tilde_norm bound norms of
#: the whole state, which have a unit only where every state has the same one (robot: m).
QP_ONLY = {"qp_residual", "slack", "barrier_curvature"}  # and grad B's Lipschitz bound: B's unit per x's squared
MIXED_STATE = {"beta", "d_bar", "d_ub_floor", "d_ub", "x_tilde_norm", "noise_bound", "monitor_floor", "d_residual",
               "lipschitz_d"}
CONTROLLER_UNITLESS = {"acc": MIXED_STATE | QP_ONLY, "robot": QP_ONLY, "timevarying": MIXED_STATE | QP_ONLY,
                       "linear": MIXED_STATE | QP_ONLY, "pendulum": MIXED_STATE | QP_ONLY}
#: The paper gives x and u no unit: only time (FMI 3) and the rate gains have one.
PAPER_UNITS = {"controller": {"alpha", "k_d", "k_b", "time", "monitor_hold"}, "plant": {"time"},
               "tracker": {"gain"}}

#: Spot checks written out by hand (not computed by the code under test).
EXPECTED = {
    ("acc", "controller"): {"v": "m/s", "z": "m", "accel": "m/s2", "accel_nom": "m/s2", "x_hat[1]": "m/s",
                            "d_hat[1]": "m/s2", "d_hat[2]": "m/s", "f_hat[1]": "m/s2", "B[1]": "m", "alpha": "1/s",
                            "k_d": "1/s", "k_b": "1/s", "headway": "s", "k_v": "1/s", "du_norm": "m/s2"},
    ("acc", "plant"): {"v": "m/s", "z": "m", "accel": "m/s2", "d_true[1]": "m/s2", "d_true[2]": "m/s",
                       "x0[2]": "m", "mass": "kg", "f0": "N", "f1": "N.s/m", "f2": "N.s2/m2"},
    ("robot", "controller"): {"p1": "m", "v2": "m/s", "beta": "m/s2", "d_bar": "m/s", "d_ub_floor": "m/s",
                              "d_ub": "m/s", "x_tilde_norm": "m", "du_norm": "m/s", "B[1]": "m2", "d_hat[2]": "m/s",
                              "radius": "m", "k_p": "1/s"},
    ("robot", "plant"): {"p1": "m", "v1": "m/s", "wind_2": "m/s", "d_true[1]": "m/s"},
    ("pendulum", "controller"): {"theta": "rad", "omega": "rad/s", "torque": "N.m", "d_hat[2]": "rad/s2",
                                 "B[2]": "rad", "look_ahead": "s", "k_p": "1/s2"},
    ("pendulum", "plant"): {"torque": "N.m", "d_true[2]": "rad/s2", "damping": "N.m.s/rad", "x0[2]": "rad/s",
                            "gravity": "m/s2"},
    ("timevarying", "plant"): {"p": "m", "tau": "s", "u": "m/s", "d_true[1]": "m/s", "d_true[2]": "1",
                               "omega": "rad/s"},
    ("linear", "plant"): {"x1": "m", "x2": "m/s", "force": "N", "eps": "N/m3", "d_true[2]": "m/s2"},
    ("linear", "controller"): {"x1": "m", "force": "N", "B[1]": "m", "d_hat[1]": "m/s"},
    ("paper", "tracker"): {"gain": "1/s"},
}
EXPECTED_FMI3 = {("pendulum", "plant"): {"der(omega)": "rad/s2", "der(theta)": "rad/s", "time": "s"},
                 ("timevarying", "plant"): {"der(tau)": "1"}, ("acc", "controller"): {"time": "s"}}

#: Parameter ranges: (scenario, role, name) -> (text on the page, FMI min or None).
EXPECTED_RANGES = {
    ("acc", "controller", "alpha"): ("> 1", None), ("acc", "controller", "k_d"): ("> 0", None),
    ("acc", "controller", "beta"): (">= 0", "0"), ("acc", "controller", "d_bar"): (">= 0", "0"),
    ("acc", "controller", "headway"): ("> 0", None), ("acc", "plant", "mass"): ("> 0", None),
    ("acc", "plant", "substeps"): (">= 1", "1"), ("pendulum", "plant", "smoothing"): ("> 0", None),
    ("robot", "controller", "radius"): ("> 0", None), ("paper", "controller", "c"): ("> 0", None),
    ("paper", "tracker", "gain"): ("> 0", None),
}


def _all_fmus(fmus, scenario_fmus):
    """[(label, path)] of every distinct FMU of the session, built once."""
    out = {path: f"{name}/fmi{fmi}/{role}" for (name, fmi), roles in scenario_fmus.items()
           for role, path in roles.items()}
    out.update({path: f"paper-build/{role}" for role, path in fmus.items()})
    return sorted((label, path) for path, label in out.items())


def _page_rows(page: str) -> dict:
    """{variable name: [cells]} of the documentation page's variable tables."""
    rows = {}
    for row in re.findall(r"<tr><td><code>(.*?)</tr>", page):
        name, rest = row.split("</code></td>", 1)
        rows[name] = re.findall(r"<td>(.*?)</td>", rest)
    return rows


# --- the units module --------------------------------------------------------------------------
@pytest.mark.parametrize("unit, exps", [("m", (0, 1, 0, 0, 0, 0, 0, 0)), ("m/s2", (0, 1, -2, 0, 0, 0, 0, 0)),
                                        ("N.m", (1, 2, -2, 0, 0, 0, 0, 0)), ("1/s", (0, 0, -1, 0, 0, 0, 0, 0)),
                                        ("N.m.s/rad", (1, 2, -1, 0, 0, 0, 0, -1)), ("1", (0,) * 8),
                                        ("kg/(m.s)", (1, -1, -1, 0, 0, 0, 0, 0)), ("m-1", (0, -1, 0, 0, 0, 0, 0, 0))])
def test_parse_unit(unit, exps):
    assert parse_unit(unit) == exps


@pytest.mark.parametrize("bad, text", [("", "non-empty"), ("meter", "got the factor 'meter'"),
                                       ("m/s/s", "one '/'"), ("m/s.kg", "in parentheses"), (" m", "without spaces")])
def test_parse_unit_rejects(bad, text):
    with pytest.raises(UnitError, match=re.escape(text)):
        parse_unit(bad)


@pytest.mark.parametrize("unit, rate", [("m", "m/s"), ("m/s", "m/s2"), ("rad/s", "rad/s2"), ("s", "1"),
                                        ("1", "1/s"), ("1/s", "1/s2"), ("N.s/m", "N.s/(m.s)"), (None, None)])
def test_per_second(unit, rate):
    assert per_second(unit) == rate


def test_interval():
    assert Interval.parse("> 1") == Interval(1.0, None, lower_open=True)
    both = Interval.parse(">= 0 and <= 1")
    assert both.text() == ">= 0 and <= 1" and both.fmi_min == 0.0 and both.fmi_max == 1.0
    assert both.contains(0.0) and both.contains(1) and not both.contains(1.5) and not both.contains(math.nan)
    strict = Interval.parse("> 0")
    assert strict.fmi_min is None and not strict.contains(0.0) and strict.contains(1e-300)
    assert not strict.contains(True)  # a bool is not a number here
    for bad, text in (("= 1", "expected one or two bounds"), ("> 2 and < 1", "nonempty"),
                      ("> 0 and > 1", "two lower bounds")):
        with pytest.raises(UnitError, match=text):
            Interval.parse(bad)


def test_gain_ranges_agree_with_filter_config():
    """GAIN_RANGES states what FilterConfig enforces: the bound itself only when it is inclusive."""
    assert set(GAIN_RANGES) == {"alpha", "k_d", "beta", "d_bar", "d_ub_floor", "k_b", "qp_max_iter", "lipschitz_d",
                                "noise_bound", "barrier_curvature", "input_delay", "monitor_floor", "monitor_hold",
                                "sampled_window"}
    for name, text in GAIN_RANGES.items():
        interval = Interval.parse(text)
        bound = interval.lower
        integer = name in ("qp_max_iter", "input_delay", "sampled_window")
        if interval.upper is not None:
            FilterConfig(**{name: int(interval.upper) if integer else interval.upper})
            with pytest.raises(ConfigError, match=name):
                FilterConfig(**{name: int(interval.upper) + 1 if integer else interval.upper + 1e-9})
        else:
            FilterConfig(**{name: int(bound) + 1 if integer else bound + 0.5})
        with pytest.raises(ConfigError, match=name):
            FilterConfig(**{name: int(bound) - 1 if integer else bound - 1e-9})
        if interval.lower_open:
            with pytest.raises(ConfigError, match=name):
                FilterConfig(**{name: bound})
        else:
            FilterConfig(**{name: int(bound) if integer else bound})


# --- units as data: PlantModel and SystemDescription -------------------------------------------
def _model(**kw):
    args = dict(name="M", n=1, m=1, dynamics=lambda t, x, u, p: u, disturbance=lambda t, x, u, p: 0 * x, x0=(0.0,),
                params={"mass": 2.0}, state_names=("x",), input_names=("f",))
    args.update(kw)
    return PlantModel(**args)


def test_plant_model_checks_units_and_ranges():
    model = _model(units={"x": "m", "mass": "kg"}, ranges={"mass": "> 0"})
    assert model.ranges["mass"] == Interval(0.0, lower_open=True)
    for kw, text in (({"units": {"y": "m"}}, "units: got the name 'y'"),
                     ({"units": {"x": "metre"}}, "got the factor 'metre'"),
                     ({"ranges": {"x": "> 0"}}, "ranges: got the name 'x'"),
                     ({"ranges": {"mass": "> 5"}}, "got the default 2.0, expected it > 5")):
        with pytest.raises(ValueError, match=re.escape(text)):
            _model(**kw)
    core = PlantCore(model)
    assert core.parameter_error() is None
    core.set_param("mass", 0.0)
    assert core.parameter_error() == "invalid parameter 'mass': got 0.0, expected mass > 0"


def _description(**kw):
    args = dict(name="S", n=1, m=1, barrier=lambda t, x, p: x - p["c"], config=FilterConfig(), sample_lower=(-1.0,),
                sample_upper=(1.0,), params={"c": 0.5, "flag": True, "count": 3}, state_names=("x",),
                input_names=("v",))
    args.update(kw)
    return SystemDescription(**args)


def test_system_description_checks_units_and_ranges():
    system = _description(units={"x": "m", "v": "m/s", "c": "m", "B[1]": "m"}, ranges={"c": "> 0", "count": ">= 1"})
    assert system.units["B[1]"] == "m"
    for kw, text in (({"units": {"flag": "m"}}, "expected units only on float parameters"),
                     ({"units": {"count": "m"}}, "expected units only on float parameters"),
                     ({"units": {"B[0]": "m"}}, "units: got the name 'B[0]'"),
                     ({"units": {"x": "m/s/s"}}, "one '/'"),
                     ({"units": ["x"]}, "expected a dict"),
                     ({"ranges": {"flag": "> 0"}}, "expected a numeric parameter"),
                     ({"ranges": {"c": "> 1"}}, "got the default 0.5, expected it > 1")):
        with pytest.raises(DescriptionError, match=re.escape(text)):
            _description(**kw)
    with pytest.raises(ConfigError, match=re.escape("parameter 'c': got -1.0, expected a number > 0")):
        system.bound_params({"c": -1.0})
    with pytest.raises(DescriptionError, match=re.escape("units['B[2]']: got barrier component 2, expected 1 .. 1")):
        validate_description(_description(units={"B[2]": "m"}), n_samples=5)


def test_controller_annotations_derive_units():
    units, ranges = controller_annotations(load_description(DESCRIPTIONS_DIR / "robot.py"), fmi_version=3)
    assert units["beta"] == "m/s2" and units["d_hat[1]"] == "m/s" and units["v1_nom"] == "m/s"
    assert units["time"] == "s" and "qp_residual" not in units
    assert ranges["alpha"].text() == "> 1" and ranges["radius"].text() == "> 0"
    with pytest.raises(ValueError, match="fmi_version: got 4"):
        controller_annotations(load_description(DESCRIPTIONS_DIR / "robot.py"), fmi_version=4)


# --- every built FMU ---------------------------------------------------------------------------
def test_every_fmu_validates_and_its_units_are_defined(fmus, scenario_fmus):
    """fmpy validate and the unit checker on every FMU of the session; the figures are printed."""
    problems, counts = {}, {"fmus": 0, "real": 0, "with_unit": 0, "units": set(), "ranged": 0}
    for label, path in _all_fmus(fmus, scenario_fmus):
        found = validate_fmu(str(path)) + unit_problems(path)
        if found:
            problems[label] = found
        md = read_model_description(str(path))
        reals = [v for v in md.modelVariables if v.type in REAL]
        counts["fmus"] += 1
        counts["real"] += len(reals)
        counts["with_unit"] += sum(v.unit is not None for v in reals)
        counts["units"] |= {u.name for u in md.unitDefinitions}
        counts["ranged"] += sum("allowed: " in (v.description or "") for v in md.modelVariables)
        role = label.rsplit("/", 1)[1]
        hand_written = label.startswith("paper-build/") and role != "controller"
        if role in ("plant", "controller") and not hand_written:  # they import the units module
            assert "resources/rise_cbf/fmi_units.py" in zipfile.ZipFile(path).namelist(), label
    print(f"\n{counts['fmus']} FMUs, {counts['with_unit']} of {counts['real']} real variables with a unit, "
          f"{len(counts['units'])} distinct units {sorted(counts['units'])}, {counts['ranged']} ranged variables")
    assert problems == {}
    assert counts["fmus"] == 28  # 6 scenarios x 2 versions x (controller, plant), the tracker, the paper build's 3


@pytest.mark.parametrize("name", NAMES)
def test_every_real_variable_that_should_have_a_unit_has_it(scenario_fmus, name):
    for fmi in (2, 3):
        for role, path in scenario_fmus[name, fmi].items():
            md = read_model_description(str(path))
            reals = {v.name: v for v in md.modelVariables if v.type in REAL}
            if name == "paper":
                expected_with_unit = PAPER_UNITS[role] & set(reals)
            elif role == "controller":
                expected_with_unit = set(reals) - CONTROLLER_UNITLESS[name]
            else:
                expected_with_unit = set(reals)
            have = {n for n, v in reals.items() if v.unit is not None}
            assert have == expected_with_unit, (path.name, sorted(have ^ expected_with_unit))
            expected = dict(EXPECTED.get((name, role), {}))
            if fmi == 3:
                expected.update(EXPECTED_FMI3.get((name, role), {}))
            assert unit_problems(path, expected) == [], path.name
            defined = {u.name for u in md.unitDefinitions}
            assert {v.unit for v in reals.values() if v.unit} == defined, path.name  # every unit used, no other


@pytest.mark.parametrize("name", NAMES)
def test_documentation_page_shows_units_and_ranges(scenario_fmus, name):
    for fmi in (2, 3):
        for role, path in scenario_fmus[name, fmi].items():
            page = zipfile.ZipFile(path).read("documentation/index.html").decode()
            assert page == documentation_html(path)  # generated from the annotated model description
            rows = _page_rows(page)
            md = read_model_description(str(path))
            for v in md.modelVariables:
                if v.causality not in ("input", "output", "parameter"):
                    continue
                cells = rows[v.name]
                assert cells[1] == (v.unit or ""), (path.name, v.name, cells)  # name | type | unit | start
                if v.causality == "parameter":
                    assert cells[3] == html.escape(allowed_range(v)), (v.name, cells)
            for (scenario, r, var), (text, fmi_min) in EXPECTED_RANGES.items():
                if (scenario, r) == (name, role):
                    variable = next(v for v in md.modelVariables if v.name == var)
                    assert allowed_range(variable) == text and variable.min == fmi_min, (path.name, var)
                    assert rows[var][3] == html.escape(text), (path.name, var, rows[var])
            if md.unitDefinitions:
                assert "<h2>Units</h2>" in page


def test_hand_written_paper_fmus_carry_their_ranges(fmus):
    tracker = read_model_description(str(fmus["tracker"]))
    gain = next(v for v in tracker.modelVariables if v.name == "gain")
    assert gain.unit == "1/s" and allowed_range(gain) == "> 0"
    plant = read_model_description(str(fmus["plant"]))
    substeps = next(v for v in plant.modelVariables if v.name == "substeps")
    assert allowed_range(substeps) == ">= 1" and substeps.min == "1"


# --- the ranges are enforced by the FMUs (FMI 3: a failed pythonfmu3 instance frees cleanly) -----
@pytest.mark.parametrize("name, role, params, text", [
    ("acc", "plant", {"mass": 0.0}, "invalid parameter 'mass': got 0.0, expected mass > 0"),
    ("pendulum", "plant", {"smoothing": -1.0}, "invalid parameter 'smoothing': got -1.0, expected smoothing > 0"),
    ("acc", "controller", {"headway": 0.0}, "parameter 'headway': got 0.0, expected a number > 0"),
])
def test_range_enforced_by_the_fmu(scenario_fmus, name, role, params, text):
    with pytest.raises(FmuCallError) as info:
        Fmu3Instance(scenario_fmus[name, 3][role], "bad", params)
    assert info.value.function.endswith("ExitInitializationMode")
    assert any(text in line for line in info.value.log), info.value.log


# --- negative controls: the checker and fmpy validate catch broken annotations ------------------
def _xml(path) -> bytes:
    return zipfile.ZipFile(path).read("modelDescription.xml")


def _with_xml(tmp_path, path, xml: bytes):
    out = tmp_path / path.name
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            dst.writestr(item, xml if item.filename == "modelDescription.xml" else src.read(item.filename))
    return out


@pytest.mark.parametrize("fmi", [2, 3])
def test_undefined_unit_is_caught(tmp_path, scenario_fmus, fmi):
    path = scenario_fmus["acc", fmi]["plant"]
    xml = _xml(path).replace(b'unit="kg"', b'unit="tonne"')
    broken = _with_xml(tmp_path, path, xml)
    assert any('The unit "tonne" of variable "mass"' in p for p in validate_fmu(str(broken)))
    assert any("got unit 'tonne', expected one of the UnitDefinitions" in p for p in unit_problems(broken))


@pytest.mark.parametrize("fmi", [2, 3])
def test_min_above_start_and_wrong_base_unit_are_caught(tmp_path, scenario_fmus, fmi):
    path = scenario_fmus["acc", fmi]["controller"]
    xml = _xml(path)
    xml = re.sub(rb'(name="beta".*?)min="0"', rb'\1min="5"', xml, count=1, flags=re.S)  # start 0.1 < min 5
    xml = xml.replace(b'<Unit name="m/s2">\n\t\t\t<BaseUnit m="1" s="-2" />',
                      b'<Unit name="m/s2">\n\t\t\t<BaseUnit m="1" s="-1" />')
    broken = _with_xml(tmp_path, path, xml)
    problems = unit_problems(broken)
    assert any("'beta': got start 0.1, expected min 5 <= start" in p for p in problems), problems
    assert any("unit 'm/s2': got BaseUnit (0, 1, -1" in p for p in problems), problems
    # fmpy validate checks neither (the schema and its unit check pass): the checker is needed
    assert validate_fmu(str(broken)) == []


def test_missing_expected_unit_is_caught(scenario_fmus):
    path = scenario_fmus["robot", 2]["controller"]
    assert unit_problems(path, {"qp_residual": "m", "nope": "m"}) == [
        "variable 'qp_residual': got unit None, expected 'm'",
        "variable 'nope': got no such variable, expected one with unit 'm'"]


def test_annotation_refuses_what_it_cannot_write(scenario_fmus):
    xml = _xml(scenario_fmus["acc", 2]["plant"])
    for units, ranges, text in (({"nope": "m"}, {}, "units: got the variable 'nope'"),
                                ({"integrator": "m"}, {}, "got a String variable, expected a Real"),
                                ({"v": "furlong"}, {}, "got the factor 'furlong'"),
                                ({}, {"mass": "> 2000"}, "got the start value 1650, expected it > 2000"),
                                ({}, {"integrator": "> 0"}, "got a String variable, expected a numeric one")):
        with pytest.raises(ValueError, match=re.escape(text)):
            annotate_model_description(xml, units, ranges)
    again = annotate_model_description(xml, {"v": "m/s"}, {"mass": "> 0"})  # idempotent on an annotated file
    assert again.count(b"allowed: &gt; 0") == xml.count(b"allowed: &gt; 0")
    assert again.count(b'<Unit name="m/s">') == 1


# --- other importers: libcosim parses the model description itself -----------------------------
def test_unit_annotated_fmi2_fmus_run_in_libcosim(scenario_fmus):
    pytest.importorskip("libcosimpy")
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)
    fmus2 = scenario_fmus["acc", 2]
    ex = CosimExecution.from_step_size(step_size=int(1e6))  # 1 ms, in ns
    observer = CosimObserver.create_last_value()
    ex.add_observer(observer)
    plant = ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmus2["plant"]), instance_name="plant"))
    ctrl = ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmus2["controller"]), instance_name="controller"))
    pv = {v.name.decode(): v.reference for v in ex.slave_variables(plant)}
    cv = {v.name.decode(): v.reference for v in ex.slave_variables(ctrl)}
    for state in ("v", "z"):
        ex.connect_real_variables(plant, pv[state], ctrl, cv[state])
    ex.connect_real_variables(ctrl, cv["accel"], plant, pv["accel"])
    assert ex.step(500)
    v, d_true = observer.last_real_values(plant, [pv["v"], pv["d_true[1]"]])
    accel, d_hat = observer.last_real_values(ctrl, [cv["accel"], cv["d_hat[1]"]])
    assert v > 10.0 and accel > 0.0                    # accelerates from 10 m/s towards v_des
    assert abs(d_hat - d_true) < 0.01                  # the observer has identified the rolling resistance
