"""State events in the harness's model-exchange engine, FMI 2 and FMI 3 alike: a bouncing ball
written in C (tests/fmi_models/bouncing_ball.c), driven 3 s at h = 1e-2 by
:class:`rise_cbf.harness.engines.model_exchange2.ModelExchangePlant2` and
:class:`rise_cbf.harness.engines.model_exchange3.ModelExchangePlant` as a co-simulation plant.

The ball falls from h0 = 1 m (g = 9.81, e = 0.7); its event indicator is h. The engine sees
the sign change at the end of the step and runs the event iteration, where the FMU bounces
the ball (h := 0, v := -e v). Negative control: with the indicator off (``indicator = 0``) the
same engine never sees the floor and the ball falls through it.
"""
from __future__ import annotations

import shutil

import numpy as np
import pytest

from c_test_models import BOUNCING_BALL_C, build_bouncing_ball
from rise_cbf.harness.engines.model_exchange2 import ModelExchangePlant2
from rise_cbf.harness.engines.model_exchange3 import ModelExchangePlant

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")

H, STOP, E, H0, G = 1e-2, 3.0, 0.7, 1.0, 9.81
ENGINES = {2: ModelExchangePlant2, 3: ModelExchangePlant}


@pytest.fixture(scope="module")
def balls(tmp_path_factory):
    root = tmp_path_factory.mktemp("balls")
    return {fmi: build_bouncing_ball(BOUNCING_BALL_C, root / f"fmi{fmi}", fmi) for fmi in (2, 3)}


def _drop(fmu, fmi: int, solver: str, indicator: float = 1.0) -> tuple:
    """(t, h, v, events) of the ball driven STOP s at H by the engine of its FMI version."""
    plant = ENGINES[fmi](fmu, "ball", {"indicator": indicator}, solver=solver, substeps=4, stop_time=STOP)
    try:
        out = plant.real_port(["h", "v"])
        n = int(round(STOP / H))
        rows = [out.get().copy()]
        for k in range(n):
            plant.do_step(k * H, H)
            rows.append(out.get().copy())
        x = np.array(rows)
        return np.arange(n + 1) * H, x[:, 0], x[:, 1], plant.events
    finally:
        plant.close()


@pytest.mark.parametrize("fmi, solver", [(2, "rk4"), (3, "rk4"), (2, "cvode"), (3, "cvode")])
def test_the_ball_bounces_and_never_goes_below_the_floor(balls, fmi, solver):
    t, h, v, events = _drop(balls[fmi], fmi, solver)
    assert h.min() >= -1e-12, (fmi, solver, h.min())
    bounces = np.flatnonzero((v[:-1] < 0) & (v[1:] > 0))
    assert len(bounces) >= 4 and events >= len(bounces)
    # the first bounce at sqrt(2 h0 / g) = 0.452 s, within a step; then up to e^2 h0 = 0.49 m
    assert abs(t[bounces[0] + 1] - np.sqrt(2 * H0 / G)) <= H
    first_flight = h[bounces[0] + 1:bounces[1] + 1]
    assert first_flight.max() == pytest.approx(E ** 2 * H0, abs=0.03)
    assert h[-1] < 0.05  # at rest on the floor by 3 s (the bounces' times sum to 2.56 s)


@pytest.mark.parametrize("fmi", [2, 3])
def test_negative_control_without_the_event_indicator_the_ball_falls_through(balls, fmi):
    t, h, v, events = _drop(balls[fmi], fmi, "rk4", indicator=0.0)
    assert events == 0
    assert h.min() < -40.0 and h[-1] == pytest.approx(H0 - 0.5 * G * STOP ** 2, rel=1e-9)
    assert np.all(np.diff(v) < 0)  # never bounced
