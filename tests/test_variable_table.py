"""The one table of the controller's parameters and outputs (rise_cbf_filter/variables.py) and
what derives from it: the configuration, the user guide's tables, and the model descriptions of
both backends (Python and native, FMI 2 and FMI 3), which must list the same variables with the
same attributes. Each check has a negative control.
"""
from __future__ import annotations

import dataclasses
import math
import re
import subprocess
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description

from rise_cbf.harness.build import variable_docs
from rise_cbf.harness.build.controller import build_controller_fmu
from rise_cbf.harness.build.model_annotations import RANGE_PREFIX
from rise_cbf.harness.build.native_controller import build_native_controller, c_compiler
from rise_cbf.harness.fmi.errors import FmuCallError
from rise_cbf.harness.fmi.fmi2_instance import FmuInstance
from rise_cbf.harness.build.paper_fmus import PAPER_DESCRIPTION
from rise_cbf.rise_cbf_filter.config import ConfigError, FilterConfig
from rise_cbf.rise_cbf_filter.system import load_description
from rise_cbf.rise_cbf_filter.variables import CONFIG_FIELDS, FMI_TYPES, VARIABLES, ControllerVariable, entries, resolve_unit

#: The checkout's user guide (the tests run against the installed package, whose default is a checkout's)
USER_GUIDE = Path(__file__).resolve().parents[1] / "docs" / "user_guide.md"

#: FMI 3 type names as FMI 2's, to compare the two versions' variables.
AS_FMI2 = {names[3]: names[2] for names in FMI_TYPES.values()}
ATTRIBUTES = ("name", "type", "causality", "variability", "initial", "start", "unit", "description", "min", "max")


@pytest.fixture(scope="module")
def controllers(tmp_path_factory):
    """The paper's controller from both backends and both FMI versions: {(backend, fmi): path}."""
    out = tmp_path_factory.mktemp("controllers")
    built = {}
    for fmi in (2, 3):
        built["python", fmi] = build_controller_fmu(PAPER_DESCRIPTION, out / f"python{fmi}", validate=False,
                                                    fmi_version=fmi)
        built["native", fmi] = build_native_controller(PAPER_DESCRIPTION, out / f"native{fmi}", fmi_version=fmi)
    return built


def attributes(path) -> list:
    """(name, type as FMI 2 names it, causality, ..., max) of every variable of a model description."""
    md = read_model_description(str(path), validate=False)
    return [tuple(AS_FMI2.get(v.type, v.type) if a == "type" else getattr(v, a) for a in ATTRIBUTES)
            for v in md.modelVariables]


def differences(got: list, expected: list) -> list:
    """One line per variable whose attributes differ (or that only one list has)."""
    lines = [f"{len(got)} variables, expected {len(expected)}"] if len(got) != len(expected) else []
    for g, e in zip(got, expected):
        if g != e:
            lines.append(", ".join(f"{a}: got {x!r}, expected {y!r}" for a, x, y in zip(ATTRIBUTES, g, e) if x != y)
                         + f" ({e[0]})")
    return lines


def table_problems(rows: list, fmi: int) -> list:
    """What the paper controller's model description ``rows`` (of :func:`attributes`) says
    differently from the table."""
    system = load_description(PAPER_DESCRIPTION)
    labels = {"state": list(system.state_names), "input": list(system.input_names), "parameter": list(system.params),
              "barrier": [f"B[{i + 1}]" for i in range(4)]}
    by_name = {r[0]: dict(zip(ATTRIBUTES, r)) for r in rows}
    problems, seen = [], []
    for entry in entries(fmi):
        for i, (name, _) in enumerate(entry.components(labels.get(entry.per, ()))):
            seen.append(name)
            v = by_name.get(name)
            if v is None:
                problems.append(f"{name}: missing")
                continue
            want = {"causality": entry.causality,
                    "unit": resolve_unit(entry.unit, [system.units.get(s) for s in system.state_names],
                                         [system.units.get(u) for u in system.input_names], i,
                                         system.units.get(name))}
            if entry.kind is not None:
                want["type"] = FMI_TYPES[entry.kind][2]
            if entry.per != "parameter":
                want["variability"] = entry.variability
            if entry.range is not None:
                want.update(min=None if entry.range.fmi_min is None else f"{entry.range.fmi_min:.16g}",
                            max=None if entry.range.fmi_max is None else f"{entry.range.fmi_max:.16g}")
                if not v["description"].endswith(RANGE_PREFIX + entry.range.text()):
                    problems.append(f"{name}: description {v['description']!r} does not end with the range")
            if entry.per is None and not v["description"].startswith(entry.description):
                problems.append(f"{name}: description {v['description']!r}, expected it to start with the table's")
            for key, value in want.items():
                if v[key] != value and not (key in ("min", "max") and value is not None and v[key] is not None
                                             and float(v[key]) == float(value)):
                    problems.append(f"{name}: {key} {v[key]!r}, expected {value!r}")
    if [r[0] for r in rows] != seen:
        problems.append(f"variables {[r[0] for r in rows]}, expected the table's order {seen}")
    return problems


# --- the table and the configuration --------------------------------------------------------------
def test_filter_config_fields_and_defaults_are_the_tables():
    fields = dataclasses.fields(FilterConfig)
    assert [f.name for f in fields] == [e.name for e in CONFIG_FIELDS]
    cfg = FilterConfig()
    for entry in CONFIG_FIELDS:
        value = getattr(cfg, entry.name)
        assert getattr(value, "value", value) == entry.default, entry.name


@pytest.mark.parametrize("entry", [e for e in CONFIG_FIELDS if e.range is not None], ids=lambda e: e.name)
def test_each_range_is_enforced_with_the_tables_words(entry):
    interval = entry.range
    integer = entry.kind == "integer"
    step = 1 if integer else 1e-9 * max(1.0, abs(interval.lower))
    outside = (interval.lower if interval.lower_open else interval.lower - step)
    with pytest.raises(ConfigError) as info:
        FilterConfig(**{entry.name: int(outside) if integer else outside})
    assert info.value.parameter == entry.name and info.value.expected == entry.expected()
    inside = interval.lower + (step if interval.lower_open else 0)  # negative control: the bound itself or just in
    FilterConfig(**{entry.name: int(inside) if integer else inside})
    if interval.upper is not None:
        with pytest.raises(ConfigError, match=re.escape(entry.expected())):
            FilterConfig(**{entry.name: int(interval.upper) + 1 if integer else interval.upper * 1.5})


def test_choices_and_finiteness():
    for entry in CONFIG_FIELDS:
        if entry.choices:
            with pytest.raises(ConfigError, match=re.escape(entry.expected())):
                FilterConfig(**{entry.name: "none of them"})
            FilterConfig(**{entry.name: entry.choices[-1 if entry.name != "qp_solver" else 0]})
        elif entry.kind == "real":
            with pytest.raises(ConfigError, match="expected a finite real number"):
                FilterConfig(**{entry.name: math.nan})


def test_a_bad_entry_is_refused():
    with pytest.raises(ValueError, match="got unit '\\[y\\]'"):
        ControllerVariable("g", "real", "parameter", "fixed", "a gain", "gain", default=1.0, unit="[y]")
    with pytest.raises(ValueError, match="got kind 'float'"):
        ControllerVariable("g", "float", "parameter", "fixed", "a gain", "gain", default=1.0)
    with pytest.raises(ValueError, match="expected both or neither"):
        ControllerVariable("g", "real", "output", "continuous", "a vector", "filter", per="state")


# --- the user guide -------------------------------------------------------------------------------
def test_the_user_guides_tables_are_the_generated_ones():
    text = USER_GUIDE.read_text(encoding="utf-8")
    variable_docs.check(text)
    assert variable_docs.render(text) == text
    assert "| `beta` | Real / Float64 | tunable | 1.5 | >= 0 |" in text


@pytest.mark.parametrize("edit, message", [
    (("| `beta` | Real / Float64 | tunable | 1.5 |", "| `beta` | Real / Float64 | tunable | 2.5 |"), "parameters table"),
    (("| `d_residual` | output |", "| `d_residual` | input |"), "variables table"),
    (("<!-- end variable table: parameters -->", ""), "0 end markers of the parameters table"),
])
def test_an_edited_table_is_caught(edit, message):
    text = USER_GUIDE.read_text(encoding="utf-8")
    assert edit[0] in text
    with pytest.raises(variable_docs.TableMismatch, match=re.escape(message)):
        variable_docs.check(text.replace(edit[0], edit[1]))


def test_the_command_checks_and_rewrites(tmp_path, capsys):
    page = tmp_path / "guide.md"
    text = USER_GUIDE.read_text(encoding="utf-8")
    page.write_text(text.replace("| `k_b` | Real / Float64 | tunable | 10 |", "| `k_b` | Real | tunable | 10 |"))
    assert variable_docs.main(["--check", "--file", str(page)]) == 1
    assert "the parameters table" in capsys.readouterr().err
    assert variable_docs.main(["--file", str(page)]) == 0
    assert page.read_text() == text
    assert variable_docs.main(["--check", "--file", str(page)]) == 0


# --- both backends, both FMI versions -------------------------------------------------------------
def test_both_backends_list_the_same_variables_with_the_same_attributes(controllers):
    rows = {key: attributes(path) for key, path in controllers.items()}
    for fmi in (2, 3):
        assert differences(rows["native", fmi], rows["python", fmi]) == [], fmi
        assert table_problems(rows["python", fmi], fmi) == [], fmi
    assert rows["python", 3][0][:3] == ("time", "Real", "independent")
    assert differences(rows["python", 3][1:], rows["python", 2]) == []
    print(f"\n{len(rows['python', 2])} variables (FMI 2), {len(rows['python', 3])} (FMI 3), the same in both "
          "backends and as the table says")


def test_the_comparison_catches_a_changed_attribute(controllers):
    rows = attributes(controllers["python", 2])
    at = next(i for i, r in enumerate(rows) if r[0] == "beta")
    for column, value in (("variability", "fixed"), ("unit", "m"), ("start", "2.0"), ("min", None)):
        changed = list(rows)
        changed[at] = tuple(value if a == column else x for a, x in zip(ATTRIBUTES, rows[at]))
        assert differences(changed, rows) == [f"{column}: got {value!r}, expected {rows[at][ATTRIBUTES.index(column)]!r}"
                                              " (beta)"]
        if column != "start":
            assert any(p.startswith("beta: ") for p in table_problems(changed, 2)), column
    assert differences(rows[:-1], rows)[0] == f"{len(rows) - 1} variables, expected {len(rows)}"
    swapped = [rows[1], rows[0], *rows[2:]]
    assert "the table's order" in table_problems(swapped, 2)[-1]
    assert VARIABLES["beta"].variability == "tunable"


# --- the checks both backends run, generated from the table ---------------------------------------
def _outside(entry):
    """A value just below the entry's lower bound (or the bound itself when it is open)."""
    lo = entry.range.lower
    if entry.kind == "integer":
        return int(lo) - (0 if entry.range.lower_open else 1)
    return lo if entry.range.lower_open else lo - 0.5


@pytest.mark.parametrize("entry", entries(2, causality="parameter", per=None, kind=("real", "integer")),
                         ids=lambda e: e.name)
def test_both_backends_refuse_a_value_out_of_range_in_the_tables_words(controllers, entry):
    """The native FMU's checks are generated from the table (model.h: NC_CONFIG_RANGES), the
    Python FMU's come from FilterConfig: the same refusal, word for word, at initialization and,
    for a tunable gain, when set after it."""
    bad = _outside(entry)
    text = f"parameter '{entry.name}': got {bad!r}, expected {entry.expected()}"
    for backend in ("python", "native"):
        with pytest.raises(FmuCallError) as info:
            FmuInstance(controllers[backend, 2], "bad", {entry.name: bad})
        assert any(text in line for line in info.value.log), (backend, info.value.log)
        good = entry.default  # negative control: the default initializes
        with FmuInstance(controllers[backend, 2], "good", {entry.name: good}) as c:
            if entry.variability == "tunable":
                c.fmu.setReal([c.variable(entry.name).valueReference], [float(bad)])
                assert any(f"{text}: set refused, value {float(good)!r} kept" in line for line in c.log.lines), \
                    (backend, list(c.log.lines))
                assert c.get_value("fault") == 3


def test_the_c_refuses_to_compile_when_its_choice_numbers_leave_the_tables_order(controllers, tmp_path):
    """filter.c numbers the modes and bound forms itself (nc_filter.h); a compile-time check ties
    that numbering to the generated table's order: a model.h with two modes swapped does not compile."""
    with zipfile.ZipFile(controllers["native", 2]) as z:
        for name in z.namelist():
            if name.startswith("sources/") and name.endswith((".c", ".h")):
                (tmp_path / name.split("/", 1)[1]).write_bytes(z.read(name))
    command = [c_compiler(), "-std=c99", "-fsyntax-only", str(tmp_path / "filter.c")]
    assert subprocess.run(command, capture_output=True, text=True).returncode == 0
    header = tmp_path / "model.h"
    text = header.read_text()
    assert "#define NC_CHOICE_MODE_ROBUST 1\n" in text
    header.write_text(text.replace("#define NC_CHOICE_MODE_ROBUST 1\n", "#define NC_CHOICE_MODE_ROBUST 2\n"))
    result = subprocess.run(command, capture_output=True, text=True)
    assert result.returncode != 0 and "nc_choice_order_matches_the_table" in result.stderr, result.stderr
