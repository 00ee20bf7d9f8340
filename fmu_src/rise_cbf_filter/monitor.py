"""The online monitor of Remark 6: is ||x_tilde|| still inside its Theorem 1 envelope?

x_tilde = x - x_hat is measurable, and Theorem 1 bounds it:
||x_tilde(t)|| <= ||d_tilde(0)|| exp(-lambda t) with ||d_tilde(0)|| = ||d(x(0))|| <= d_bar
(the observer starts from d_hat(0) = 0). The sampled loop never reaches 0: its
x_tilde settles at a chatter floor set by beta h and the discretisation, which the
envelope cannot follow, so the monitor compares with
max(d_bar exp(-lambda t), monitor_floor). A trip (||x_tilde|| above it) means the
observer is not identifying d as Theorem 1 says, for example because condition (7)
fails along the loop; the bound d_UB then has no guarantee behind it.

Optional fallback (``monitor_hold`` > 0 s): from a trip on, for ``monitor_hold``
seconds, chi falls back to d_bar ||grad B_i||, the robust bound of Assumption 3,
which keeps S invariant without the observer (the filter is as conservative as the
'robust' mode meanwhile). The hold ends ``monitor_hold`` seconds after the last sample
outside the envelope.
"""
from __future__ import annotations

import math

from .config import FilterConfig, Mode


class GuaranteeMonitor:
    """Remark 6 as a per-sample check, with the optional d_bar fallback.

    Parameters
    ----------
    config : FilterConfig
        d_bar, the rate lambda, ``monitor_floor``, ``monitor_hold``, the mode.
    n : int
        State dimension.

    Attributes
    ----------
    guarantee : int
        1 while the last sample was inside the envelope (mode 'robust': always 1, the
        d_bar bound needs no observer; mode 'model': 0, nothing is guaranteed).
    trips : int
        How often ``guarantee`` went from 1 to 0.
    hold_until : float
        The fallback acts for t < hold_until (-inf when it never tripped).
    """

    def __init__(self, config: FilterConfig, n: int):
        self.config = config
        self.n = int(n)
        self.reset()

    def reset(self) -> None:
        self.guarantee = 0 if self.config.mode is Mode.MODEL else 1
        self.trips = 0
        self.hold_until = -math.inf

    def envelope(self, elapsed: float) -> float:
        """max(d_bar exp(-lambda t), monitor_floor) at ``elapsed`` seconds since the first step."""
        cfg = self.config
        return max(cfg.d_bar * math.exp(-cfg.rate * elapsed), cfg.monitor_floor)

    def check(self, t: float, elapsed: float, x_tilde_norm: float) -> tuple:
        """The verdict at sample t, without changing the monitor (see :meth:`commit`).

        Returns
        -------
        (guarantee, trips, fallback) : (int, int, bool)
            ``fallback`` True when chi must use d_bar over this step.
        """
        cfg = self.config
        if cfg.mode is not Mode.RISE:
            return self.guarantee, self.trips, False
        floor = cfg.monitor_floor
        # the envelope is at least the floor: exp is needed only above it
        inside = x_tilde_norm <= floor or x_tilde_norm <= self.envelope(elapsed)
        if inside and self.guarantee:
            return 1, self.trips, t < self.hold_until
        trips = self.trips + (1 if (self.guarantee and not inside) else 0)
        hold_until = self.hold_until
        if not inside and cfg.monitor_hold > 0.0:
            hold_until = t + cfg.monitor_hold
        return (1 if inside else 0), trips, t < hold_until

    def commit(self, t: float, guarantee: int, trips: int) -> None:
        """Take the verdict of :meth:`check` once the step is taken."""
        if self.config.mode is Mode.RISE and not guarantee and self.config.monitor_hold > 0.0:
            self.hold_until = t + self.config.monitor_hold
        self.guarantee, self.trips = guarantee, trips

    def get_state(self) -> dict:
        return {"guarantee": self.guarantee, "trips": self.trips,
                "hold_until": None if self.hold_until == -math.inf else self.hold_until}

    def set_state(self, state: dict) -> None:
        self.guarantee = int(state["guarantee"])
        self.trips = int(state["trips"])
        self.hold_until = -math.inf if state["hold_until"] is None else float(state["hold_until"])
