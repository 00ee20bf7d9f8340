"""The disturbance measured from the state's increments (the 'sampled' bound's data).

At sample k the controller knows the last W samples x_j, their step lengths h_j and
the known dynamics it evaluated there at the input the plant applied,
F_j = f(x_j) + g(x_j) u^a_j. Over the window

    d_m = (x_k - x_{k-W}) / H - sum_j h_j F_j / H,   H = sum_j h_j

is the time average of d over the last W intervals (exactly, for an Euler plant; with an
O(h) error otherwise). W = 1 is the last interval alone; a longer window divides the
measurement noise on the increment by W (its 2 eps / H term) at the price of comparing
d_hat_k with an older average (the L_d reach term). See docs/sampled_bound.md.
"""
from __future__ import annotations

import math
from collections import deque


class IncrementMeter:
    """A ring of the last ``window`` samples and what they give.

    Parameters
    ----------
    n : int
        State dimension.
    window : int
        W >= 1, the number of intervals averaged.

    Notes
    -----
    Call :meth:`measure` at sample k (before anything else changes), then :meth:`push`
    once the step is taken, with the input the plant applies over [t_k, t_k+1).
    """

    def __init__(self, n: int, window: int = 1):
        self.n = int(n)
        self.window = int(window)
        self.reset()

    def reset(self) -> None:
        # (x_j, h_j, F_j, u^a_j) per sample, and v_j = ||F(x_j+1, u^a_j) - F_j||, the known
        # dynamics' change over interval j (known one sample later), for the W - 1 intervals
        # before the newest
        self._samples = deque(maxlen=self.window)
        self._variation = deque(maxlen=max(1, self.window - 1))

    @property
    def empty(self) -> bool:
        return not self._samples

    def __len__(self) -> int:
        return len(self._samples)

    def last_input(self):
        """u^a of the newest sample (the input applied over the last interval), or None."""
        return self._samples[-1][3] if self._samples else None

    def measure(self, x: list, f: list, gu_last: list, d_hat: list) -> tuple:
        """What the window says at sample k (nothing is changed: see :meth:`push`).

        Parameters
        ----------
        x : list of n floats
            x_k (measured).
        f : list of n floats
            f(x_k).
        gu_last : list of n floats
            g(x_k) u^a of the newest sample's input (for that interval's variation).
        d_hat : list of n floats
            d_hat_k.

        Returns
        -------
        (residual, reach, last_step, variation, span, newest_variation) : floats
            ||d_m - d_hat_k||; max_j ||x_k - x_j|| over the window; ||x_k - x_{k-1}||;
            max_j v_j (with the newest interval's); H; v of the newest interval. Call
            only when the window is not empty.
        """
        samples = self._samples
        x_new, h_new, f_new, _ = samples[-1]
        v_new = math.hypot(*[(a + b) - c for a, b, c in zip(f, gu_last, f_new)])
        last_step = math.hypot(*[a - c for a, c in zip(x, x_new)])
        if len(samples) == 1:
            # one interval: (x_k - x_k-1) / h - F_k-1
            residual = math.hypot(*[((a - c) / h_new - fp) - dh for a, c, fp, dh in zip(x, x_new, f_new, d_hat)])
            return residual, last_step, last_step, v_new, h_new, v_new
        span = 0.0
        weighted = [0.0] * self.n
        reach = 0.0
        for xj, hj, fj, _ in samples:
            span += hj
            weighted = [w + hj * v for w, v in zip(weighted, fj)]
            reach = max(reach, math.hypot(*[a - c for a, c in zip(x, xj)]))
        x_old = samples[0][0]
        residual = math.hypot(*[((a - c) - w) / span - dh for a, c, w, dh in zip(x, x_old, weighted, d_hat)])
        variation = max(v_new, max(self._variation)) if self._variation else v_new
        return residual, reach, last_step, variation, span, v_new

    def push(self, x: list, h: float, known_rate: list, u_applied: list, newest_variation=None) -> None:
        """Sample k taken: x_k, h_k, F_k = f(x_k) + g(x_k) u^a_k, u^a_k, and the variation
        :meth:`measure` gave for the interval before it (None at the first sample)."""
        self._samples.append((x, h, known_rate, u_applied))
        if newest_variation is not None:
            self._variation.append(newest_variation)

    def get_state(self) -> dict:
        return {"window": self.window, "samples": [[list(x), h, list(f), list(u)] for x, h, f, u in self._samples],
                "variation": list(self._variation)}

    def set_state(self, state: dict) -> None:
        if int(state["window"]) != self.window:
            raise ValueError(f"increment window: got {state['window']!r}, expected {self.window}")
        self.reset()
        for x, h, f, u in state["samples"]:
            self._samples.append(([float(v) for v in x], float(h), [float(v) for v in f], [float(v) for v in u]))
        self._variation.extend(float(v) for v in state["variation"])
