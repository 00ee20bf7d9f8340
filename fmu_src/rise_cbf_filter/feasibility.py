"""Remark 7 before deployment: the uniform margin of K_UB(x) and a search for its worst point.

Remark 7 asks that

    K_UB(x) = {u in Psi(x) : grad B_i^T (f + g u) + d_bar ||grad B_i|| <= -k_b B_i(x) for all i}

be nonempty at every x of the safe set S = {x : B(x) <= 0}. :func:`uniform_margin` measures
it at one point by a linear program: the largest s such that some u in Psi(x) meets every
row with s to spare (s >= 0 means K_UB(x) is nonempty). :func:`search_worst_margin` looks
for the smallest margin over S intersected with the sample box, in four stages:

1. the random samples of S it is given (the ones the rest of the validation uses);
2. dense samples of the boundary of S (within the box): random lines through the box,
   marched and bisected where they cross between S and its complement (a point with
   B_i = 0), and their ends on the box's faces that lie in S. They are screened by a
   cheap upper bound of the margin
   (:func:`margin_upper_bound`, each row on its own, no LP); the LP is solved at the
   lowest-screened, mutually distant ones and at an even spread of the rest;
3. local minimisation (Nelder-Mead, derivative free) of the margin from the few worst,
   mutually distant points of stages 1-2, constrained to S and the box by projection
   (clip to the box, then pull back towards a point of S to the boundary of S);
4. a compass (pattern) search with halving steps around the best point found.

The worst margin is where K_UB is tightest; it usually lies on the boundary of S (the term
-k_b B_i relaxes the rows inside S), often between any finite set of random samples. The
search is deterministic (seeded) and returns the worst margin, its point, which stage
found it and how many points were evaluated. It is a search, not a proof: see
``docs/remark7_search.md``.

This module needs numpy and scipy only (no FMI), so it runs at build time and in tests.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Optional, Sequence

import numpy as np

#: Cap on the Remark 7 margin (the LP is unbounded when the inputs are).
MARGIN_CAP = 1e6


class FeasibilityError(ValueError):
    """Arguments of the feasibility search that cannot work (got ..., expected ...)."""


def _scipy_optimize():
    """scipy.optimize, imported on first use: it costs about 0.6 s (measured), and the
    controller FMU imports this module but solves these programs only when a description
    is validated (at build time)."""
    import scipy.optimize  # start-up cost, see above

    return scipy.optimize


def _rows_of_k_ub(jac, b, f, g, k_b, d_bar, b_dot):
    """(J g (r, m), right-hand sides (r,)) of the K_UB rows (J g) u <= -k_b B - dB/dt - J f - d_bar |grad B_i|."""
    jac = np.atleast_2d(np.asarray(jac, dtype=float))
    b = np.asarray(b, dtype=float).ravel()
    f = np.asarray(f, dtype=float).ravel()
    g = np.atleast_2d(np.asarray(g, dtype=float))
    r, n = jac.shape
    if b.shape != (r,) or f.shape != (n,) or g.shape[0] != n:
        raise FeasibilityError(f"K_UB rows: got B {b.shape}, J {jac.shape}, f {f.shape}, g {g.shape}, "
                               f"expected ({r},), (r, n), ({n},), ({n}, m)")
    rhs = -k_b * b - jac @ f - d_bar * np.linalg.norm(jac, axis=1)
    if b_dot is not None:
        b_dot = np.asarray(b_dot, dtype=float).ravel()
        if b_dot.shape != (r,):
            raise FeasibilityError(f"K_UB rows: got dB/dt of shape {b_dot.shape}, expected ({r},)")
        rhs = rhs - b_dot
    return jac @ g, rhs


def uniform_margin(jac: np.ndarray, b: np.ndarray, f: np.ndarray, g: np.ndarray, k_b: float, d_bar: float,
                   input_lower: np.ndarray, input_upper: np.ndarray, rows: Optional[tuple] = None,
                   b_dot: Optional[np.ndarray] = None, cap: float = MARGIN_CAP) -> float:
    """The largest uniform margin s with which K_UB(x) of Remark 7 is met at one point.

    Solves the linear program (variables u and s)::

        maximise s  subject to  (J g) u + s 1 <= -k_b B - dB/dt - J f - d_bar ||grad B_i||  (row i),
                                A_u u <= b_u,   input_lower <= u <= input_upper,   s <= cap.

    Parameters
    ----------
    jac : ndarray, shape (r, n)
        Barrier Jacobian at x (row i is grad B_i^T).
    b : ndarray, shape (r,)
        B(x).
    f : ndarray, shape (n,)
        Known drift at x (with the secondary model).
    g : ndarray, shape (n, m)
        Input gain at x.
    k_b, d_bar : float
        Class-K gain of gamma_i = k_b B_i and the disturbance bound.
    input_lower, input_upper : ndarray, shape (m,)
        Box of Psi(x) (+-inf where unbounded).
    rows : tuple of (ndarray (k, m), ndarray (k,)), optional
        General input rows A_u u <= b_u of Psi(x).
    b_dot : ndarray, shape (r,), optional
        dB/dt at (t, x) of a time-varying barrier (the filter adds it to the CBF
        condition); None: 0.
    cap : float
        Upper bound of s (the LP is unbounded when the inputs are).

    Returns
    -------
    float
        s* (>= 0: K_UB(x) nonempty; ``cap``: unbounded), or -inf when the LP has no
        solution (Psi(x) empty) or the solver fails.
    """
    a, rhs = _rows_of_k_ub(jac, b, f, g, k_b, d_bar, b_dot)
    r, m = a.shape
    a_ub = np.hstack([a, np.ones((r, 1))])
    if rows is not None:
        a_u = np.atleast_2d(np.asarray(rows[0], dtype=float))
        b_u = np.asarray(rows[1], dtype=float).ravel()
        if a_u.size:
            if a_u.shape[1] != m or a_u.shape[0] != b_u.shape[0]:
                raise FeasibilityError(f"input rows: got A_u {a_u.shape}, b_u {b_u.shape}, expected (k, {m}), (k,)")
            a_ub = np.vstack([a_ub, np.hstack([a_u, np.zeros((a_u.shape[0], 1))])])
            rhs = np.r_[rhs, b_u]
    bounds = [(lo if np.isfinite(lo) else None, hi if np.isfinite(hi) else None)
              for lo, hi in zip(np.asarray(input_lower, dtype=float), np.asarray(input_upper, dtype=float))]
    c = np.zeros(m + 1)
    c[-1] = -1.0
    res = _scipy_optimize().linprog(c, A_ub=a_ub, b_ub=rhs, bounds=bounds + [(None, cap)], method="highs")
    return float(-res.fun) if res.status == 0 else -math.inf


def margin_upper_bound(jac: np.ndarray, b: np.ndarray, f: np.ndarray, g: np.ndarray, k_b: float, d_bar: float,
                       input_lower: np.ndarray, input_upper: np.ndarray, b_dot: Optional[np.ndarray] = None,
                       cap: float = MARGIN_CAP) -> float:
    """A cheap upper bound of :func:`uniform_margin`: each K_UB row on its own, no LP.

    min_i (rhs_i - min over the input box of (J g)_i u), capped at ``cap``: dropping the
    coupling between the rows (one u for all of them) and the general input rows only
    enlarges the feasible set. It equals the margin when r = 1 and Psi(x) is the box.
    The parameters are those of :func:`uniform_margin` (shapes (r, n), (r,), (n,),
    (n, m), (m,), (m,), (r,)).

    Returns
    -------
    float
        An upper bound of the uniform margin (< 0: K_UB(x) is empty for certain).
    """
    a, rhs = _rows_of_k_ub(jac, b, f, g, k_b, d_bar, b_dot)
    lo = np.asarray(input_lower, dtype=float)
    hi = np.asarray(input_upper, dtype=float)
    with np.errstate(invalid="ignore"):
        least = np.where(a > 0.0, a * lo, np.where(a < 0.0, a * hi, 0.0)).sum(axis=1)  # min of a_i u on the box
    return float(min(cap, np.min(rhs - least)))


class Remark7Margin:
    """The margin LP and its cheap upper bound at a state, from a description's callbacks.

    Parameters
    ----------
    point_data : callable
        ``point_data(x) -> (J (r, n), B (r,), f (n,), g (n, m), rows, dB/dt)`` at x of
        shape (n,); ``rows`` is ``(A_u (k, m), b_u (k,))`` or None, ``dB/dt`` (r,) or None.
    k_b, d_bar : float
    input_lower, input_upper : array_like, shape (m,)
    cap : float
    """

    def __init__(self, point_data: Callable, k_b: float, d_bar: float, input_lower, input_upper,
                 cap: float = MARGIN_CAP):
        self.point_data, self.k_b, self.d_bar, self.cap = point_data, float(k_b), float(d_bar), cap
        self.input_lower = np.asarray(input_lower, dtype=float).ravel()
        self.input_upper = np.asarray(input_upper, dtype=float).ravel()

    def __call__(self, x: np.ndarray) -> float:
        """:func:`uniform_margin` at x, shape (n,)."""
        jac, b, f, g, rows, b_dot = self.point_data(x)
        return uniform_margin(jac, b, f, g, self.k_b, self.d_bar, self.input_lower, self.input_upper, rows=rows,
                              b_dot=b_dot, cap=self.cap)

    def upper_bound(self, x: np.ndarray) -> float:
        """:func:`margin_upper_bound` at x, shape (n,)."""
        jac, b, f, g, _, b_dot = self.point_data(x)
        return margin_upper_bound(jac, b, f, g, self.k_b, self.d_bar, self.input_lower, self.input_upper,
                                  b_dot=b_dot, cap=self.cap)


@dataclass(frozen=True)
class SearchSettings:
    """Budget of :func:`search_worst_margin` beyond the random samples.

    Attributes
    ----------
    n_lines : int or None
        Random lines through the sample box whose crossings of the boundary of S, and
        whose ends on the box's faces that lie in S, are the boundary points (all screened
        by the cheap bound when one is given); None: ``128 n``. 0 skips stage 2.
    n_boundary : int or None
        Boundary points at which the LP is solved (half the lowest-screened, half an even
        spread); None: ``32 n``. 0 skips stage 2.
    n_starts : int
        Local searches, from the worst mutually distant points found so far. 0 skips.
    local_evaluations : int or None
        Margin evaluations per local search; None: ``20 + 10 n``.
    refine_evaluations : int or None
        Margin evaluations of the final pattern search; None: ``20 + 10 n``. 0 skips.
    bisections : int
        Bisection steps per boundary point (it lies within 2^-bisections of a march step
        of B = 0).
    line_steps : int
        March points per unit of box-normalised length along a line (a part of S, or of
        its complement, thinner than 1 / line_steps can be stepped over).
    march_steps : int
        Points on the segment from a point of S to a trial point before bisection, when a
        local search pulls the trial point back into S.
    start_separation : float
        Least distance, in box-normalised coordinates (each side of the box = 1, max
        norm), between two local-search starts or two screened boundary points.
    initial_step : float
        Initial simplex size of the local search, box-normalised.
    """

    n_lines: Optional[int] = None
    n_boundary: Optional[int] = None
    n_starts: int = 4
    local_evaluations: Optional[int] = None
    refine_evaluations: Optional[int] = None
    bisections: int = 30
    line_steps: int = 32
    march_steps: int = 8
    start_separation: float = 0.05
    initial_step: float = 0.03

    def __post_init__(self):
        for key in ("n_lines", "n_boundary", "local_evaluations", "refine_evaluations"):
            v = getattr(self, key)
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0):
                raise FeasibilityError(f"SearchSettings.{key}: got {v!r}, expected None or an integer >= 0")
        for key, least in (("n_starts", 0), ("march_steps", 1), ("bisections", 1), ("line_steps", 1)):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < least:
                raise FeasibilityError(f"SearchSettings.{key}: got {v!r}, expected an integer >= {least}")
        for key in ("start_separation", "initial_step"):
            v = getattr(self, key)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and 0.0 < v < 1.0):
                raise FeasibilityError(f"SearchSettings.{key}: got {v!r}, expected a number in (0, 1)")


#: The default budget (what ``validate_description`` and ``rise-cbf build`` use).
DEFAULT_SEARCH = SearchSettings()

#: The random samples alone (the check before the worst-case search; it can be fooled).
RANDOM_ONLY = SearchSettings(n_lines=0, n_boundary=0, n_starts=0, refine_evaluations=0)


@dataclass
class WorstMargin:
    """What :func:`search_worst_margin` found.

    Attributes
    ----------
    margin : float
        Smallest uniform margin found (< 0: K_UB(x) empty there; Remark 7 refused).
    point : ndarray, shape (n,)
        The point of S (within the sample box) attaining it.
    found_by : str
        How it was found, e.g. ``"random sample 17 of 300"``, ``"boundary point 5 of 512
        (B[2] = 0)"``, ``"local search (Nelder-Mead) from random sample 17 of 300"``, with
        ``", refined by pattern search"`` when the last stage improved it.
    n_evaluated : int
        Points at which the margin LP was solved (all stages).
    n_screened : int
        Boundary points at which the cheap upper bound was evaluated.
    random_margin : float
        Smallest margin over the random samples alone (what sampling alone reports).
    random_point : ndarray, shape (n,)
        The random sample attaining it.
    stage_margins : dict
        Smallest margin after each stage run: ``{"random": .., "boundary": .., "local":
        .., "refinement": ..}`` (cumulative: each is the minimum so far).
    """

    margin: float
    point: np.ndarray
    found_by: str
    n_evaluated: int
    n_screened: int
    random_margin: float
    random_point: np.ndarray
    stage_margins: dict = field(default_factory=dict)


class _Found(Exception):
    """Stops the search at once: a point where the LP has no solution (margin -inf)."""


class _Budget(Exception):
    """Stops one local search: its evaluations are used up."""


class _Search:
    """Book-keeping of one search: the callbacks, the box, the best point and its label."""

    def __init__(self, margin, barrier, lower, upper, state_names, barrier_tolerance):
        self.margin_fn, self.barrier_fn = margin, barrier
        self.lower, self.upper = lower, upper
        self.width = upper - lower
        self.names = state_names
        self.tol = barrier_tolerance
        self.n_evaluated = 0
        self.n_screened = 0
        self.best = (math.inf, None, "")
        self.log = []  # (margin, point, label, anchor in S) of every stage-1/2 point

    # --- S and the box ---------------------------------------------------------------
    def inside(self, x) -> bool:
        # max B <= 0, False for NaN (one reduction: this is the search's most frequent call)
        return bool(np.asarray(self.barrier_fn(x), dtype=float).max() <= 0.0)

    def clip(self, x):
        return np.minimum(np.maximum(x, self.lower), self.upper)

    def normalised(self, x):
        return (np.asarray(x) - self.lower) / self.width

    def bisect(self, inside, outside, steps):
        """(point of S, point outside S) within 2^-steps of the segment of each other."""
        for _ in range(steps):
            mid = 0.5 * (inside + outside)
            if self.inside(mid):
                inside = mid
            else:
                outside = mid
        return inside, outside

    def project(self, y, anchor, settings):
        """A point of S within the box: y clipped to the box, else pulled back towards
        ``anchor`` (in S) to the first exit of S on the segment."""
        y = self.clip(y)
        if self.inside(y):
            return y
        prev = anchor
        for k in range(1, settings.march_steps + 1):
            trial = anchor + (k / settings.march_steps) * (y - anchor)
            if not self.inside(trial):
                return self.bisect(prev, trial, settings.bisections)[0]
            prev = trial
        return prev  # not reached: y itself is outside S

    # --- the margin --------------------------------------------------------------------
    def evaluate(self, x, label):
        value = float(self.margin_fn(x))
        self.n_evaluated += 1
        if value != value:
            raise FeasibilityError(f"margin at x = {_fmt(x)}: got NaN, expected a number or -inf")
        if value < self.best[0]:
            self.best = (value, np.array(x, dtype=float), label)
            if value == -math.inf:
                raise _Found
        return value

    def where(self, x, exited_component=None):
        """Which boundary pieces x lies on: ``B[i] = 0`` and sample-box faces."""
        parts = []
        if exited_component is not None:
            parts.append(f"B[{exited_component + 1}] = 0")
        else:
            b = np.asarray(self.barrier_fn(x), dtype=float)
            parts += [f"B[{i + 1}] = 0" for i in np.flatnonzero(b >= -self.tol)]
        for j in range(x.size):
            if x[j] <= self.lower[j]:
                parts.append(f"sample-box face {self.names[j]} = lower")
            elif x[j] >= self.upper[j]:
                parts.append(f"sample-box face {self.names[j]} = upper")
        return ", ".join(parts) if parts else "interior"


def _fmt(x):
    return "[" + ", ".join(f"{v:.6g}" for v in np.asarray(x).ravel()) + "]"


def search_worst_margin(margin: Callable, barrier: Callable, lower: Sequence[float], upper: Sequence[float],
                        samples: np.ndarray, settings: SearchSettings = DEFAULT_SEARCH, seed: int = 0,
                        screen: Optional[Callable] = None, state_names: Optional[Sequence[str]] = None,
                        barrier_tolerance: float = 1e-9) -> WorstMargin:
    """Smallest Remark 7 margin over S within the sample box: samples, boundary, local search.

    Parameters
    ----------
    margin : callable
        ``margin(x) -> float`` for x of shape (n,): the uniform margin at x (e.g. a
        :class:`Remark7Margin`); -inf stops the search (K_UB(x) cannot be met at all).
    barrier : callable
        ``barrier(x) -> (r,)``: B(x); x is in S when every component is <= 0.
    lower, upper : sequence of float, shape (n,)
        The sample box (finite, lower < upper); every point searched lies in it.
    samples : ndarray, shape (N, n)
        Random samples of S in the box (N >= 1), in the order they are numbered in
        ``found_by`` (1-based).
    settings : SearchSettings
        Budget of stages 2-4 (:data:`DEFAULT_SEARCH`; :data:`RANDOM_ONLY` runs stage 1 only).
    seed : int
        Seed of the boundary points (the search is deterministic for a given seed).
    screen : callable, optional
        ``screen(x) -> float``, a cheap upper bound of ``margin(x)`` (e.g.
        :meth:`Remark7Margin.upper_bound`) that picks which boundary points get the LP;
        None: an even spread of them.
    state_names : sequence of str, optional
        Names of the states, for the box faces in ``found_by``; ``x[1]``, ... by default.
    barrier_tolerance : float
        |B_i| below which a point counts as on B_i = 0 in ``found_by``.

    Returns
    -------
    WorstMargin
    """
    lower = np.asarray(lower, dtype=float).ravel()
    upper = np.asarray(upper, dtype=float).ravel()
    n = lower.size
    if upper.shape != (n,) or not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))) \
            or np.any(lower >= upper):
        raise FeasibilityError(f"sample box: got lower {_fmt(lower)}, upper {_fmt(upper)}, expected finite "
                               f"vectors of one length with lower < upper")
    samples = np.asarray(samples, dtype=float)
    if samples.ndim != 2 or samples.shape[1] != n or samples.shape[0] < 1:
        raise FeasibilityError(f"samples: got shape {samples.shape}, expected (N, {n}) with N >= 1")
    if not isinstance(settings, SearchSettings):
        raise FeasibilityError(f"settings: got {type(settings).__name__}, expected a SearchSettings")
    names = list(state_names) if state_names is not None else [f"x[{j + 1}]" for j in range(n)]
    if len(names) != n:
        raise FeasibilityError(f"state_names: got {len(names)} names, expected {n}")

    s = _Search(margin, barrier, lower, upper, names, barrier_tolerance)
    stages = {}
    try:
        _random_stage(s, samples)
    except _Found:
        pass
    random_margin, random_point = s.best[0], s.best[1]
    stages["random"] = random_margin
    try:
        # the cap everywhere: unbounded inputs, nothing to find; -inf: nothing worse to find
        if -math.inf < s.best[0] < MARGIN_CAP:
            if settings.n_lines != 0 and settings.n_boundary != 0:
                _boundary_stage(s, settings, seed, screen)
                stages["boundary"] = s.best[0]
            if settings.n_starts > 0:
                _local_stage(s, settings)
                stages["local"] = s.best[0]
            if settings.refine_evaluations != 0:
                _refine_stage(s, settings)
                stages["refinement"] = s.best[0]
    except _Found:
        pass
    value, point, label = s.best
    return WorstMargin(margin=value, point=point, found_by=label, n_evaluated=s.n_evaluated,
                       n_screened=s.n_screened, random_margin=random_margin, random_point=random_point,
                       stage_margins=stages)


def _random_stage(s: _Search, samples):
    count = len(samples)
    for i, x in enumerate(samples):
        label = f"random sample {i + 1} of {count}"
        s.log.append((s.evaluate(x, label), x, label, x))


def _boundary_points(s: _Search, n_lines, settings, rng):
    """Points of the boundary of S within the box, from random lines: [(point, anchor in S, where)].

    Each line passes through a uniform random point of the box in a uniform random
    direction (its crossings are spread over the whole boundary, roughly in proportion to
    area, where rays from a few points would bunch); its chord through the box is marched
    in steps of at most 1 / line_steps (box-normalised) and every change between S and its
    complement is bisected to B = 0.
    The chord's ends on the box's faces are boundary points of S within the box when they
    lie in S.
    """
    n = s.lower.size
    out = []
    for _ in range(n_lines):
        z0 = rng.uniform(0.0, 1.0, n)
        d = rng.normal(size=n)
        d /= np.linalg.norm(d)
        with np.errstate(divide="ignore", invalid="ignore"):
            t_a, t_b = (0.0 - z0) / d, (1.0 - z0) / d  # where the line meets each pair of faces
        lo = float(np.max(np.where(d != 0.0, np.minimum(t_a, t_b), -np.inf)))
        hi = float(np.min(np.where(d != 0.0, np.maximum(t_a, t_b), np.inf)))
        steps = max(2, int(math.ceil((hi - lo) * settings.line_steps)))
        xs = s.lower + np.clip(z0 + np.linspace(lo, hi, steps + 1)[:, None] * d, 0.0, 1.0) * s.width
        inside = [s.inside(x) for x in xs]
        for end in (0, steps):
            if inside[end]:
                out.append((xs[end], xs[end], s.where(xs[end])))
        for k in range(steps):
            if inside[k] != inside[k + 1]:
                a, b = (xs[k], xs[k + 1]) if inside[k] else (xs[k + 1], xs[k])
                point, beyond = s.bisect(a, b, settings.bisections)
                exited = int(np.argmax(np.asarray(s.barrier_fn(beyond), dtype=float)))
                out.append((point, a, s.where(point, exited)))
    return out


def _boundary_stage(s: _Search, settings, seed, screen):
    n = s.lower.size
    lines = 128 * n if settings.n_lines is None else settings.n_lines
    lp_count = 32 * n if settings.n_boundary is None else settings.n_boundary
    points = _boundary_points(s, lines, settings, np.random.default_rng((seed, 7)))
    total = len(points)
    if not total:
        return
    picked = []
    if screen is not None:
        values = np.empty(total)
        for i, (point, _, _) in enumerate(points):
            values[i] = float(screen(point))
            s.n_screened += 1
        z_all = s.normalised(np.array([point for point, _, _ in points]))
        chosen = np.empty((0, n))
        for i in np.argsort(values, kind="stable"):
            if len(picked) >= (lp_count + 1) // 2:
                break
            if not len(chosen) or np.min(np.max(np.abs(chosen - z_all[i]), axis=1)) >= settings.start_separation:
                picked.append(int(i))
                chosen = np.vstack([chosen, z_all[i]])
    taken = set(picked)
    rest = [i for i in range(total) if i not in taken]
    if rest and lp_count > len(picked):
        spread = np.unique(np.linspace(0, len(rest) - 1, min(len(rest), lp_count - len(picked))).round().astype(int))
        picked += [rest[k] for k in spread]
    for i in sorted(picked):
        point, anchor, where = points[i]
        label = f"boundary point {i + 1} of {total} ({where})"
        s.log.append((s.evaluate(point, label), point, label, anchor))


def _distinct_starts(s: _Search, k, separation):
    """The k worst logged points, each at least ``separation`` (box-normalised) from the others."""
    order = sorted(range(len(s.log)), key=lambda i: s.log[i][0])
    chosen = []
    for i in order:
        z = s.normalised(s.log[i][1])
        if all(np.max(np.abs(z - s.normalised(s.log[c][1]))) >= separation for c in chosen):
            chosen.append(i)
            if len(chosen) == k:
                break
    return [s.log[i] for i in chosen]


def _local_stage(s: _Search, settings):
    n = s.lower.size
    budget = 20 + 10 * n if settings.local_evaluations is None else settings.local_evaluations
    if budget == 0:
        return
    for value, start, label, anchor in _distinct_starts(s, settings.n_starts, settings.start_separation):
        if value >= MARGIN_CAP:
            continue
        tag = f"local search (Nelder-Mead) from {label}"
        z0 = s.normalised(start)
        used = [0]

        def objective(z, anchor=anchor, tag=tag, z0=z0, value=value, used=used):
            if np.array_equal(z, z0):
                return value  # the start, already evaluated
            if used[0] >= budget:
                raise _Budget  # Nelder-Mead checks maxfev only between its steps
            used[0] += 1
            return s.evaluate(s.project(s.lower + z * s.width, anchor, settings), tag)

        simplex = np.vstack([z0] + [z0 + settings.initial_step * e for e in np.eye(n)])
        # a vertex beyond the box is mirrored into it (the projection would flatten the simplex)
        simplex = np.where(simplex > 1.0, 2.0 * z0 - simplex, simplex)
        try:
            _scipy_optimize().minimize(objective, z0, method="Nelder-Mead",
                                       options=dict(maxfev=budget + 1, initial_simplex=simplex, xatol=1e-9, fatol=1e-12))
        except _Budget:
            pass


def _refine_stage(s: _Search, settings):
    n = s.lower.size
    budget = 20 + 10 * n if settings.refine_evaluations is None else settings.refine_evaluations
    value, point, label = s.best
    if point is None or value >= MARGIN_CAP:
        return
    anchors = np.array([entry[3] for entry in s.log])
    anchor = anchors[int(np.argmin(np.max(np.abs(s.normalised(anchors) - s.normalised(point)), axis=1)))]
    tag = f"{label}, refined by pattern search"
    z, step, used = s.normalised(point), 0.01, 0
    while step > 1e-7 and used < budget:
        improved = False
        for j in range(n):
            for sign in (1.0, -1.0):
                if used >= budget:
                    break
                trial = z.copy()
                trial[j] += sign * step
                x = s.project(s.lower + np.clip(trial, 0.0, 1.0) * s.width, anchor, settings)
                before = s.best[0]
                s.evaluate(x, tag)
                used += 1
                if s.best[0] < before:
                    z, improved = s.normalised(x), True
        if not improved:
            step *= 0.5
