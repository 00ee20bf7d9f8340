"""Builders of the C test models in tests/fmi_models/: their model descriptions, compiled with gcc
against the FMI headers that ship in the fmpy wheel (:func:`c_robot_plant.compile_fmu` of examples/).

* :func:`build_state_space` (``tests/fmi_models/state_space.c``): an FMI 3 linear state-space plant
  with model exchange and co-simulation. ``arrays=True``: the FMI 3 reference ``StateSpace``
  kind, inputs ``u`` and outputs ``y`` as arrays, matrices ``A``, ``B``, ``C``, ``D`` (and the
  nominal model ``A0``, ``B0`` that the array output ``d_true`` is relative to) as array
  parameters, their sizes ``m``, ``n``, ``r`` structural parameters. ``arrays=False``: its scalar
  twin, the same library with the default sizes (m = 1, n = 2, r = C = I) and one scalar per
  element, named like the linear description's variables (``x1``, ``x2``, ``force``,
  ``d_true[1]``, ``d_true[2]``; parameters ``a11`` .. ``a22``, ``b1``, ``b2``).
* :func:`build_bouncing_ball` (``tests/fmi_models/bouncing_ball.c``): a bouncing ball as an FMI 2
  or FMI 3 model-exchange FMU.

Builds go through the harness's build cache (one build per session; tests/conftest.py).
"""
from __future__ import annotations

import sys
import uuid
from pathlib import Path

from rise_cbf.harness.build.cache import cached_build
from rise_cbf.harness.build.native_toolchain import c_compiler

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
from c_robot_plant import compile_fmu, refusing_functions  # noqa: E402

MODELS = Path(__file__).resolve().parent / "fmi_models"
STATE_SPACE_C = MODELS / "state_space.c"
BOUNCING_BALL_C = MODELS / "bouncing_ball.c"
#: The scalar twin's element value references: 1000 v + k + 1 (state_space.c).
ELEMENT_BASE = 1000


def _float64(name, vr, causality, variability="continuous", start=None, dims=(), extra=""):
    start_text = f' start="{start}"' if start is not None else ""
    body = "".join(f'<Dimension valueReference="{d}"/>' for d in dims)
    tag = f'    <Float64 name="{name}" valueReference="{vr}" causality="{causality}" variability="{variability}"' \
          f'{start_text}{extra}'
    return f"{tag}>{body}</Float64>" if body else tag + "/>"


def _document(name: str, guid: str, variables: list, outputs, derivatives, initial, interfaces: str,
              fmi: int = 3, indicators=()) -> str:
    if fmi == 3:
        structure = "".join(f'<Output valueReference="{vr}"/>' for vr in outputs) + \
            "".join(f'<ContinuousStateDerivative valueReference="{vr}"/>' for vr in derivatives) + \
            "".join(f'<InitialUnknown valueReference="{vr}"/>' for vr in initial) + \
            "".join(f'<EventIndicator valueReference="{vr}"/>' for vr in indicators)
        head = f'<fmiModelDescription fmiVersion="3.0" modelName="{name}" instantiationToken="{guid}"'
    else:
        structure = "<Outputs>" + "".join(f'<Unknown index="{i}"/>' for i in outputs) + "</Outputs>" + \
            "<Derivatives>" + "".join(f'<Unknown index="{i}"/>' for i in derivatives) + "</Derivatives>"
        head = (f'<fmiModelDescription fmiVersion="2.0" modelName="{name}" guid="{guid}" '
                f'numberOfEventIndicators="{len(indicators)}"')
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n{head} generationTool="rise-cbf-fmu tests (C, gcc)">\n'
            f"{interfaces}\n  <DefaultExperiment startTime=\"0\" stopTime=\"2\" stepSize=\"0.001\"/>\n"
            "  <ModelVariables>\n" + "\n".join(variables) + "\n  </ModelVariables>\n"
            f"  <ModelStructure>{structure}</ModelStructure>\n</fmiModelDescription>\n")


def _state_space_arrays(guid: str, name: str) -> str:
    uint = '    <UInt64 name="{0}" valueReference="{1}" causality="structuralParameter" variability="fixed" ' \
           'start="{2}" description="{3}"/>'
    variables = [
        _float64("time", 0, "independent"),
        uint.format("m", 1, 1, "number of inputs"), uint.format("n", 2, 2, "number of states"),
        uint.format("r", 3, 2, "number of outputs"),
        _float64("A", 4, "parameter", "fixed", "0 1 -1 -0.5", (2, 2)),
        _float64("B", 5, "parameter", "fixed", "0 1", (2, 1)),
        _float64("C", 6, "parameter", "fixed", "1 0 0 1", (3, 2)),
        _float64("D", 7, "parameter", "fixed", "0 0", (3, 1)),
        _float64("x0", 8, "parameter", "fixed", "0 0", (2,)),
        _float64("A0", 9, "parameter", "fixed", "0 1 -1 -0.5", (2, 2)),
        _float64("B0", 10, "parameter", "fixed", "0 1", (2, 1)),
        _float64("u", 11, "input", start="0", dims=(1,)),
        _float64("y", 12, "output", dims=(3,)),
        _float64("x", 13, "local", dims=(2,)),
        _float64("der(x)", 14, "local", dims=(2,), extra=' derivative="13"'),
        _float64("d_true", 15, "output", dims=(2,)),
    ]
    interfaces = (f'  <ModelExchange modelIdentifier="{name}" needsCompletedIntegratorStep="false"/>\n'
                  f'  <CoSimulation modelIdentifier="{name}" canHandleVariableCommunicationStepSize="true"/>')
    return _document(name, guid, variables, (12, 15), (14,), (12, 14, 15), interfaces)


def _state_space_scalars(guid: str, name: str) -> str:
    def element(v, k):
        return ELEMENT_BASE * v + k + 1

    params = [("a11", 4, 0, 0.0), ("a12", 4, 1, 1.0), ("a21", 4, 2, -1.0), ("a22", 4, 3, -0.5),
              ("b1", 5, 0, 0.0), ("b2", 5, 1, 1.0), ("x0_1", 8, 0, 0.0), ("x0_2", 8, 1, 0.0)]
    variables = [_float64("time", 0, "independent")]
    variables += [_float64(p, element(v, k), "parameter", "fixed", repr(s)) for p, v, k, s in params]
    variables += [_float64("force", element(11, 0), "input", start="0"),
                  _float64("x1", element(12, 0), "output"), _float64("x2", element(12, 1), "output"),
                  _float64("s1", element(13, 0), "local"), _float64("s2", element(13, 1), "local"),
                  _float64("der(s1)", element(14, 0), "local", extra=f' derivative="{element(13, 0)}"'),
                  _float64("der(s2)", element(14, 1), "local", extra=f' derivative="{element(13, 1)}"'),
                  _float64("d_true[1]", element(15, 0), "output"), _float64("d_true[2]", element(15, 1), "output")]
    outputs = [element(12, 0), element(12, 1), element(15, 0), element(15, 1)]
    derivatives = [element(14, 0), element(14, 1)]
    interfaces = (f'  <ModelExchange modelIdentifier="{name}" needsCompletedIntegratorStep="false"/>\n'
                  f'  <CoSimulation modelIdentifier="{name}" canHandleVariableCommunicationStepSize="true"/>')
    return _document(name, guid, variables, outputs, derivatives, outputs + derivatives, interfaces)


@cached_build(toolchain=c_compiler)
def build_state_space(source: Path, out_dir: Path, arrays: bool = True) -> Path:
    """``StateSpace.fmu`` (``arrays``) or ``StateSpaceScalars.fmu`` (its scalar twin) in ``out_dir``,
    compiled from ``source`` (:data:`STATE_SPACE_C`)."""
    name = "StateSpace" if arrays else "StateSpaceScalars"
    guid = "{" + str(uuid.uuid4()) + "}"
    code = Path(source).read_text()
    code += refusing_functions(code, 3)
    xml = (_state_space_arrays if arrays else _state_space_scalars)(guid, name)
    return compile_fmu(Path(out_dir), name, code, xml, c_compiler(), platform="x86_64-linux")


def _ball_fmi2_variables() -> list:
    rows = []
    specs = [("h", "output", "continuous", None, "calculated"), ("der(h)", "local", "continuous", None, "calculated"),
             ("v", "output", "continuous", None, "calculated"), ("der(v)", "local", "continuous", None, "calculated"),
             ("g", "parameter", "fixed", 9.81, "exact"), ("e", "parameter", "fixed", 0.7, "exact"),
             ("h0", "parameter", "fixed", 1.0, "exact"), ("v0", "parameter", "fixed", 0.0, "exact"),
             ("indicator", "parameter", "fixed", 1.0, "exact")]
    derivative = {"der(h)": 1, "der(v)": 3}  # FMI 2: the 1-based index of the state
    for vr, (name, causality, variability, start, initial) in enumerate(specs):
        attrs = f' start="{start!r}"' if start is not None else ""
        attrs += f' derivative="{derivative[name]}"' if name in derivative else ""
        rows.append(f'    <ScalarVariable name="{name}" valueReference="{vr}" causality="{causality}" '
                    f'variability="{variability}" initial="{initial}"><Real{attrs}/></ScalarVariable>')
    return rows


def _ball_fmi3_variables() -> list:
    specs = [("h", 0, "output", None), ("der(h)", 1, "local", None), ("v", 2, "output", None),
             ("der(v)", 3, "local", None)]
    rows = [_float64(n, vr, c, extra=f' derivative="{vr - 1}"' if n.startswith("der") else "")
            for n, vr, c, _ in specs]
    rows += [_float64(n, vr, "parameter", "fixed", repr(s)) for n, vr, s in
             (("g", 4, 9.81), ("e", 5, 0.7), ("h0", 6, 1.0), ("v0", 7, 0.0), ("indicator", 8, 1.0))]
    return rows + [_float64("time", 9, "independent")]


@cached_build(toolchain=c_compiler)
def build_bouncing_ball(source: Path, out_dir: Path, fmi: int) -> Path:
    """``BouncingBall<fmi>.fmu``, a model-exchange FMU compiled from ``source`` (:data:`BOUNCING_BALL_C`)."""
    if fmi not in (2, 3):
        raise ValueError(f"fmi: got {fmi!r}, expected 2 or 3")
    name = f"BouncingBall{fmi}"
    guid = "{" + str(uuid.uuid4()) + "}"
    code = f"#define FMI_VERSION {fmi}\n" + Path(source).read_text()
    code += refusing_functions(code, fmi)
    interface = f'  <ModelExchange modelIdentifier="{name}"/>'
    if fmi == 3:
        xml = _document(name, guid, _ball_fmi3_variables(), (0, 2), (1, 3), (0, 1, 2, 3), interface, 3, (0,))
    else:
        xml = _document(name, guid, _ball_fmi2_variables(), (1, 3), (2, 4), (), interface, 2, (0,))
    return compile_fmu(Path(out_dir), name, code, xml, c_compiler(),
                       platform="x86_64-linux" if fmi == 3 else "linux64")
