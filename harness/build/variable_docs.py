"""The user guide's tables of the controller's variables and parameters, from the variable table.

``python -m rise_cbf.harness.build.variable_docs`` rewrites the tables between their markers in
``docs/user_guide.md`` from :data:`rise_cbf.rise_cbf_filter.variables.CONTROLLER_VARIABLES`;
``--check`` only says whether the committed tables are the generated ones (exit 1 if not;
``tests/test_variable_table.py`` runs the same check).

The variables table names the paper's controller's variables (``scenarios/descriptions/paper.py``:
two states ``x[1]``, ``x[2]``, two inputs ``u[1]``, ``u[2]``, four barrier components); a
controller built from another description names its families after that description's
``state_names``, ``input_names`` and barrier components.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Optional

from rise_cbf.rise_cbf_filter.variables import ALL_BOUND_FORMS, ALL_MODES, FMI_TYPES, UNIT_FORMS, entries

#: The user guide, relative to the repository.
USER_GUIDE = Path(__file__).resolve().parents[2] / "docs" / "user_guide.md"
#: The blocks this module writes: {name: (start marker, end marker)}.
MARKERS = {name: (f"<!-- variable table: {name} (python -m rise_cbf.harness.build.variable_docs) -->",
                  f"<!-- end variable table: {name} -->") for name in ("variables", "parameters")}

#: The paper controller's component labels, and how a family's description names its component.
PAPER_LABELS = {"state": ("x[1]", "x[2]"), "input": ("u[1]", "u[2]"),
                "barrier": ("B[1]", "B[2]", "B[3]", "B[4]")}
GENERIC_LABELS = {"state": "x_i", "input": "u_i", "barrier": "B_i"}


class TableMismatch(ValueError):
    """The committed tables are not the generated ones (the message says which)."""


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def _type(kind: str) -> str:
    names = FMI_TYPES[kind]
    return names[2] if names[2] == names[3] else f"{names[2]} / {names[3]}"


def _acts(values: tuple, everything: tuple) -> str:
    return "all" if set(values) == set(everything) else ", ".join(f"`{v.value}`" for v in values)


def _unit(form: Optional[str]) -> str:
    return f"`{form}`" if form else ""


def _row_name(entry) -> str:
    names = [name for name, _ in entry.components(PAPER_LABELS.get(entry.per, ()))]
    return ", ".join(f"`{n}`" for n in names)


def _row_description(entry) -> str:
    if entry.per is None:
        return entry.description
    label = GENERIC_LABELS[entry.per]
    return entry.description.format(label=label, i="i", nominal=f"{label}_nom", system="")


def _legend(rows: list) -> str:
    used = sorted({e.unit for e in rows if e.unit in UNIT_FORMS})
    return "Units: " + "; ".join(f"`{form}` {UNIT_FORMS[form]}" for form in used) + "."


def variables_table() -> str:
    """The Markdown table of the inputs and outputs (and FMI 3's ``time``) of the paper's controller."""
    rows = [e for e in entries(causality=("independent", "input", "output")) if e.per != "parameter"]
    lines = ["| name | causality | type (FMI 2 / 3) | unit | modes | meaning |",
             "| --- | --- | --- | --- | --- | --- |"]
    for e in rows:
        causality = e.causality if e.nominal_law_causality is None else \
            f"{e.causality} ({e.nominal_law_causality} with a built-in nominal law)"
        if e.fmi_versions == (3,):
            causality += ", FMI 3 only"
        lines.append(f"| {_row_name(e)} | {causality} | {_type(e.kind)} | {_unit(e.unit)} | "
                     f"{_acts(e.modes, ALL_MODES)} | {_cell(_row_description(e))} |")
    return "\n".join(lines) + "\n\n" + _legend(rows)


def parameters_table() -> str:
    """The Markdown table of the controller's configuration parameters."""
    rows = entries(2, causality="parameter", per=None)
    lines = ["| name | type (FMI 2 / 3) | variability | default | allowed | unit | modes | bound forms | meaning |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for e in rows:
        allowed = ", ".join(f"`{c}`" for c in e.choices) if e.choices else e.range.text()
        default = f"`{e.default}`" if isinstance(e.default, str) else f"{e.default:g}"
        lines.append(f"| `{e.name}` | {_type(e.kind)} | {e.variability} | {default} | {allowed} | {_unit(e.unit)} | "
                     f"{_acts(e.modes, ALL_MODES)} | {_acts(e.bound_forms, ALL_BOUND_FORMS)} | "
                     f"{_cell(e.description)} |")
    return "\n".join(lines) + "\n\n" + _legend(rows)


TABLES = {"variables": variables_table, "parameters": parameters_table}


def _block(name: str) -> str:
    start, end = MARKERS[name]
    return f"{start}\n{TABLES[name]()}\n{end}"


def _span(text: str, name: str) -> tuple:
    start, end = MARKERS[name]
    if text.count(start) != 1 or text.count(end) != 1 or text.index(start) > text.index(end):
        raise TableMismatch(f"{USER_GUIDE.name}: got {text.count(start)} start and {text.count(end)} end markers of "
                            f"the {name} table, expected one of each, in order ({start!r} ... {end!r})")
    return text.index(start), text.index(end) + len(end)


def render(text: str) -> str:
    """``text`` (a user guide) with every table block replaced by the generated one."""
    for name in TABLES:
        a, b = _span(text, name)
        text = text[:a] + _block(name) + text[b:]
    return text


def check(text: str) -> None:
    """Raise TableMismatch naming the first table of ``text`` that is not the generated one."""
    for name in TABLES:
        a, b = _span(text, name)
        got, want = text[a:b].splitlines(), _block(name).splitlines()
        if got != want:
            line = next((i for i, (g, w) in enumerate(zip(got, want)) if g != w), min(len(got), len(want)))
            raise TableMismatch(
                f"{USER_GUIDE.name}, the {name} table, line {line + 1} of the block: got "
                f"{(got[line] if line < len(got) else '(nothing)')!r}, expected "
                f"{(want[line] if line < len(want) else '(nothing)')!r}: run python -m rise_cbf.harness.build.variable_docs")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rise_cbf.harness.build.variable_docs", description=__doc__.split("\n")[0])
    parser.add_argument("--check", action="store_true", help="only check that the committed tables are current")
    parser.add_argument("--file", type=Path, default=USER_GUIDE, help="the Markdown file (default: the user guide)")
    args = parser.parse_args(argv)
    text = args.file.read_text(encoding="utf-8")
    try:
        if args.check:
            check(text)
            print(f"{args.file}: the variable tables are current")
            return 0
        args.file.write_text(render(text), encoding="utf-8")
    except TableMismatch as err:
        print(f"python -m rise_cbf.harness.build.variable_docs: {err}", file=sys.stderr)
        return 1
    print(f"wrote the variable tables of {args.file}")
    return 0


__all__ = ["variables_table", "parameters_table", "render", "check", "TableMismatch", "MARKERS", "USER_GUIDE"]

if __name__ == "__main__":
    sys.exit(main())
