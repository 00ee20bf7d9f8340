"""Barrier descriptions: vector B(x) with S = {x : B(x) <= 0}, its Jacobian, gamma(x)."""
from __future__ import annotations

from typing import Callable

import numpy as np


class Barrier:
    """A vector CBF candidate B: R x R^n -> R^r given by callables ``(t, x)``.

    Parameters
    ----------
    n, r : int
        State dimension and number of barrier components.
    value : callable
        ``value(t, x) -> ndarray (r,)``, B(t, x).
    jacobian : callable
        ``jacobian(t, x) -> ndarray (r, n)``, row i is grad_x B_i(t, x)^T.
    names : sequence of str, optional
        One name per component (for logs and reports).
    time_derivative : callable, optional
        ``time_derivative(t, x) -> ndarray (r,)``, the partial derivative dB/dt of a
        barrier that moves. None (default) means B does not depend on t; the CBF
        condition then has no dB/dt term.
    """

    def __init__(self, n: int, r: int, value: Callable, jacobian: Callable, names=None,
                 time_derivative: Callable = None):
        self.n, self.r = int(n), int(r)
        self._value, self._jacobian = value, jacobian
        self.time_derivative = time_derivative
        self.names = list(names) if names is not None else [f"B[{i + 1}]" for i in range(self.r)]
        if len(self.names) != self.r:
            raise ValueError(f"names: got {len(self.names)} names, expected {self.r}")

    @property
    def time_varying(self) -> bool:
        """True when B depends on t (a time derivative was given)."""
        return self.time_derivative is not None

    def value(self, t: float, x: np.ndarray) -> np.ndarray:
        """B(t, x), shape (r,)."""
        return self._value(t, x)

    def jacobian(self, t: float, x: np.ndarray) -> np.ndarray:
        """J_B(t, x) = dB/dx, shape (r, n)."""
        return self._jacobian(t, x)


class BoxBarrier(Barrier):
    """The paper's square generalised to a box: B = (-x_1 - c, x_1 - c, ..., -x_n - c, x_n - c).

    For n = 2 this is exactly Sec. V's B(x) = (-x1 - c, x1 - c, -x2 - c, x2 - c); the
    Jacobian is constant, so :meth:`jacobian` returns one read-only array.
    """

    def __init__(self, n: int, c: float):
        if not (np.isfinite(c) and c > 0.0):
            raise ValueError(f"c: got {c!r}, expected a finite half-width c > 0")
        self.c = float(c)
        rows = []
        names = []
        for j in range(n):
            for sign, label in ((-1.0, "lower"), (1.0, "upper")):
                row = np.zeros(n)
                row[j] = sign
                rows.append(row)
                names.append(f"x[{j + 1}] {label}")
        jac = np.array(rows)
        jac.setflags(write=False)
        self._jac = jac
        super().__init__(n, 2 * n, self._box_value, lambda t, x: self._jac, names)

    def _box_value(self, t: float, x: np.ndarray) -> np.ndarray:
        return self._jac @ x - self.c


class LinearGamma:
    """gamma(x) = k_b B(x) (Sec. V); nonnegative just outside S as Definition 1 asks."""

    def __init__(self, k_b: float):
        self.k_b = float(k_b)

    def __call__(self, b_value: np.ndarray) -> np.ndarray:
        """gamma from the already evaluated B(x), shape (r,)."""
        return self.k_b * b_value
