"""Input constraints psi(x, u) <= 0 as linear inequalities A_u(x) u <= b_u(x)."""
from __future__ import annotations

import numpy as np


class InputConstraints:
    """No constraint on u (Psi(x) = R^m, as in Sec. V). Base class of the others.

    Subclasses give rows ``A_u(x) u <= b_u(x)`` and optional box bounds handled as
    variable bounds by the QP.
    """

    def __init__(self, m: int):
        self.m = int(m)

    @property
    def n_rows(self) -> int:
        """Number of general linear rows (box bounds excluded)."""
        return 0

    def rows(self, x: np.ndarray, t: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """(A_u(x), b_u(x)) with shapes (k, m) and (k,)."""
        return np.zeros((0, self.m)), np.zeros(0)

    def box(self, x: np.ndarray, t: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) bounds on u, shape (m,) each; +-inf where unbounded."""
        return np.full(self.m, -np.inf), np.full(self.m, np.inf)


class BoxInputConstraints(InputConstraints):
    """lower <= u <= upper, element-wise (either side may be infinite)."""

    def __init__(self, lower, upper):
        lower = np.asarray(lower, dtype=float).ravel()
        upper = np.asarray(upper, dtype=float).ravel()
        if lower.shape != upper.shape:
            raise ValueError(f"lower, upper: got shapes {lower.shape} and {upper.shape}, expected equal shapes")
        if np.any(np.isnan(lower)) or np.any(np.isnan(upper)):
            raise ValueError("lower, upper: got NaN, expected numbers or +-inf")
        if np.any(lower > upper):
            i = int(np.argmax(lower > upper))
            raise ValueError(f"u[{i + 1}] bounds: got lower {lower[i]} > upper {upper[i]}, expected lower <= upper")
        super().__init__(lower.shape[0])
        self.lower, self.upper = lower, upper

    def box(self, x, t=0.0):
        return self.lower, self.upper


class LinearInputConstraints(InputConstraints):
    """A_u u <= b_u with constant A_u (k, m) and b_u (k,)."""

    def __init__(self, a_u, b_u):
        a_u = np.atleast_2d(np.asarray(a_u, dtype=float))
        b_u = np.asarray(b_u, dtype=float).ravel()
        if a_u.shape[0] != b_u.shape[0]:
            raise ValueError(f"A_u, b_u: got {a_u.shape[0]} and {b_u.shape[0]} rows, expected the same number")
        if not (np.all(np.isfinite(a_u)) and np.all(np.isfinite(b_u))):
            raise ValueError("A_u, b_u: got non-finite entries, expected finite values")
        super().__init__(a_u.shape[1])
        self.a_u, self.b_u = a_u, b_u

    @property
    def n_rows(self):
        return self.a_u.shape[0]

    def rows(self, x, t=0.0):
        return self.a_u, self.b_u
