"""Names of the outputs of the paper's controller FMU, for loops that read it by hand.

The engines (:mod:`rise_cbf.harness.engines.dispatch`) record every output of a model description; these
lists are for the tests and benchmarks that drive the controller FMU with their own
ports (:class:`rise_cbf.harness.fmi.fmi2_instance.FmuInstance`, :class:`rise_cbf.harness.engines.master.Component`).
They are the table's (:data:`rise_cbf.rise_cbf_filter.variables.CONTROLLER_VARIABLES`) for the paper's
shape.
"""
from __future__ import annotations

from rise_cbf.rise_cbf_filter.variables import entries

#: The paper's states and inputs (``scenarios/descriptions/paper.py``) and its barrier's size.
PAPER_STATES = ("x[1]", "x[2]")
PAPER_INPUTS = ("u[1]", "u[2]")
PAPER_BARRIERS = 4
_LABELS = {"state": PAPER_STATES, "input": PAPER_INPUTS, "barrier": tuple(f"B[{i + 1}]" for i in range(PAPER_BARRIERS))}


def paper_outputs(kind: str, group: str) -> tuple:
    """The names of the paper controller's outputs of one kind ('real', 'integer') and table group."""
    return tuple(name for e in entries(causality="output", kind=kind, group=group)
                 for name, _ in e.components(_LABELS.get(e.per, ())))


#: Real and Integer outputs of every controller built from ``scenarios/descriptions/paper.py``.
CONTROLLER_REALS = paper_outputs("real", "filter")
CONTROLLER_INTEGERS = paper_outputs("integer", "filter")
#: The online monitor's outputs (issue 10), in controllers built since; recorded when present.
MONITOR_REALS = paper_outputs("real", "monitor")
MONITOR_INTEGERS = paper_outputs("integer", "monitor")
