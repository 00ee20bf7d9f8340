"""Fixed-step co-simulation master (Gauss-Seidel) over FMI 2 co-simulation FMUs.

Semantics, per communication step k (t_k = t0 + k h):

1. The components are stepped in the given order. Each one's inputs are set from the
   current output values (so a component sees the outputs its predecessors computed
   in this same step), then ``doStep(t_k, t_{k+1} - t_k)`` is called (see :func:`time_grid`).
2. Every component's outputs are read right after its ``doStep``, so the components
   after it in the order see them in the same step (the usual Gauss-Seidel master).
3. Row k of the record holds every output at t_k: for *sampled* components
   (controllers: outputs computed from the inputs at t_k and held over [t_k, t_k + h))
   the values read after their ``doStep`` of step k; for *integrating* components
   (plants, and every FMU that declares nothing: FMI's rule, outputs after ``doStep``
   are at t_k + h) the values before it (row 0: after initialization).

With the order tracker -> controller -> plant this is exactly the paper's Euler loop:
u_k = kappa*(x_k), x_{k+1} = x_k + h (f_k(x_k) + u_k). Putting the plant first would
feed it u_{k-1}: a one-step delay (what a Jacobi master does).

``coupling="jacobi"`` is the other common semantics, and the one of libcosim's
fixed-step algorithm: every component's inputs are set from the outputs of the previous
step, then all components step, then all outputs are read (row k still records the
sampled components' outputs of step k and the plants' outputs at t_k). The plant then
applies u_{k-1} over step k and the controller sees u_nom_{k-1}: a delay of one step h
on every connection out of a sampled component. Before the first step both read every
output once after initialization (what libcosim transfers after
``fmi2ExitInitializationMode``).

Sensor noise (``noise=SensorNoise(sigma, seed, source)``): at the start of every step,
before any input is set, each Real output of ``source`` that feeds a connection gets
N(0, sigma^2) added (one draw per step and per output, from
``numpy.random.default_rng(seed)``, in column order); every connection out of it carries
that measured value, so all its readers see the same sensor. The source's outputs, and
the record's columns of them, stay the true values; the measured ones are recorded as
``measured.<variable>``. The draws are the same under both couplings.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Optional, Sequence

import numpy as np

from rise_cbf.harness.fmi.errors import FmuCallError

from rise_cbf.harness.fmi.fmi2_instance import FmuInstance
from rise_cbf.harness.ssp.system_structure import COUPLINGS


@dataclass
class Component:
    """An instance in the loop and how its outputs relate to time.

    Attributes
    ----------
    instance : FmuInstance
    real_outputs : list of str
        Real outputs to read every step (and record).
    integer_outputs : list of str
        Integer outputs to read every step (recorded as floats).
    integrating : bool
        True for plants (outputs at t + h after doStep), False for sampled components.
    """

    instance: FmuInstance
    real_outputs: Sequence[str]
    integer_outputs: Sequence[str] = ()
    integrating: bool = False


@dataclass(frozen=True)
class Connection:
    """``dst.dst_var <- src.src_var`` (Real variables, by instance name)."""

    src: str
    src_var: str
    dst: str
    dst_var: str


@dataclass(frozen=True)
class SensorNoise:
    """Seeded Gaussian noise on what one component sends to the others (module docstring).

    Attributes
    ----------
    sigma : float
        Standard deviation, per output value and step (> 0).
    seed : int
    source : str
        The instance whose connected Real outputs are measured with noise (the plant).
    """

    sigma: float
    seed: int = 0
    source: str = "plant"

    def __post_init__(self):
        if not (isinstance(self.sigma, float) and np.isfinite(self.sigma) and self.sigma > 0.0):
            raise ValueError(f"sensor noise sigma: got {self.sigma!r}, expected a finite float > 0")


#: Rows of noise drawn at a time (the draws do not depend on it).
NOISE_BLOCK = 4096


@dataclass
class Record:
    """What one run recorded.

    Attributes
    ----------
    t : ndarray (N,)
    columns : list of str
        ``"<instance>.<variable>"`` for every recorded output.
    data : ndarray (N, len(columns))
    completed : bool
        False when the run stopped early (``error`` says why).
    wall_s : float
    warnings : dict
        Warning-status log messages per instance.
    logs : dict
        The last log lines per instance (filled by the caller that owns the instances).
    parameters_read : dict
        {instance: {parameter: value}}: the bound parameters as read back from each FMU
        after initialization (filled by the engine).
    stepping_loop : str
        Which loop stepped the FMUs: 'python' (:meth:`CoSimulation.run`), 'c'
        (:func:`rise_cbf.harness.engines.c_loop.run_master_c`) or 'libcosim'.
    stepping_loop_reason : str, optional
        Why the C loop did not run, when it did not (filled by the fmpy engine).
    initial : ndarray (len(columns),), optional
        Every recorded output as read right after initialization, before the first step: the
        values at t0 that a Jacobi step hands on (the controller's u applied over the first
        step), which the FMUs of this project compute as their step-0 values; None when the
        engine gives none.
    """

    t: np.ndarray
    columns: list
    data: np.ndarray
    completed: bool = True
    error: Optional[str] = None
    wall_s: float = 0.0
    warnings: dict = field(default_factory=dict)
    logs: dict = field(default_factory=dict)
    parameters_read: dict = field(default_factory=dict)
    stepping_loop: str = "python"
    stepping_loop_reason: Optional[str] = None
    initial: Optional[np.ndarray] = None

    def column(self, name: str) -> np.ndarray:
        try:
            return self.data[:, self.columns.index(name)]
        except ValueError:
            raise KeyError(f"no recorded column '{name}'; recorded: {', '.join(self.columns)}") from None

    def columns_like(self, prefix: str, count: int) -> np.ndarray:
        """Columns ``prefix[1]`` .. ``prefix[count]`` stacked, shape (N, count)."""
        return np.stack([self.column(f"{prefix}[{i + 1}]") for i in range(count)], axis=1)


def time_grid(start_time: float, step: float, n: int) -> np.ndarray:
    """The n + 1 communication points t_0 .. t_n.

    When start and step are whole numbers of nanoseconds the points are computed as
    libcosim does (integer ns, then t = ns / 1e9) and the step passed to ``doStep`` is
    t_{k+1} - t_k: both engines then hand the FMUs bit-identical times. Otherwise
    t_k = start + k step.
    """
    start_ns, step_ns = int(round(start_time * 1e9)), int(round(step * 1e9))
    exact = step_ns > 0 and start_ns / 1e9 == start_time and step_ns / 1e9 == step
    if exact:
        return (start_ns + step_ns * np.arange(n + 1, dtype=np.int64)) / 1e9
    return start_time + step * np.arange(n + 1)


def step_count(start_time: float, stop_time: float, step: float) -> int:
    """The number of communication steps from start to stop; ValueError unless stop - start
    is a positive whole multiple of the step (what the engines that count steps need)."""
    n = int(round((stop_time - start_time) / step))
    if n < 1 or abs(n * step - (stop_time - start_time)) > 1e-9 * max(1.0, stop_time):
        raise ValueError(f"stop_time - start_time = {stop_time - start_time!r} is not a positive multiple of "
                         f"step = {step!r}")
    return n


class CoSimulation:
    """Couple components with connections and step them at a fixed step.

    Parameters
    ----------
    components : sequence of Component
        In calling order.
    connections : sequence of Connection
    coupling : str
        'gauss-seidel' (default: each component sees its predecessors' outputs of the
        same step) or 'jacobi' (every component sees the previous step's outputs).
    noise : SensorNoise, optional
        Measurement noise on the connections out of one component.
    """

    def __init__(self, components: Sequence[Component], connections: Sequence[Connection],
                 coupling: str = "gauss-seidel", noise: Optional[SensorNoise] = None):
        if coupling not in COUPLINGS:
            raise ValueError(f"coupling: got {coupling!r}, expected one of {', '.join(COUPLINGS)}")
        self.coupling = coupling
        self.components = list(components)
        names = [c.instance.name for c in self.components]
        if len(set(names)) != len(names):
            raise ValueError(f"instance names: got {names}, expected unique names")
        self._by_name = {c.instance.name: c for c in self.components}
        # one array holds every Real output; each port reads straight into its slice
        self.columns = []
        slices = []
        for c in self.components:
            start = len(self.columns)
            self.columns += [f"{c.instance.name}.{v}" for v in c.real_outputs]
            slices.append((start, len(self.columns)))
        self.n_real = len(self.columns)
        for c in self.components:
            self.columns += [f"{c.instance.name}.{v}" for v in c.integer_outputs]
        self.noise = noise
        if noise is not None and noise.source not in self._by_name:
            raise ValueError(f"sensor noise: unknown source instance '{noise.source}', expected one of {names}")
        # the noisy outputs: the source's Real outputs that feed a connection, in column order;
        # their measured values live after the Real outputs, and those connections read them
        reals = self.columns[:self.n_real]
        self._noisy = sorted({reals.index(f"{k.src}.{k.src_var}") for k in connections
                              if noise is not None and k.src == noise.source and f"{k.src}.{k.src_var}" in reals})
        self._slices = slices
        self._connections = list(connections)
        self._buffer = np.zeros(self.n_real + len(self._noisy))
        self.values = self._buffer[:self.n_real]
        self._out_ports, self._int_ports, self._in_ports, self._in_index = [], [], [], []
        for c, (a, b) in zip(self.components, slices):
            self._out_ports.append(c.instance.real_port(c.real_outputs, self.values[a:b]))
            self._int_ports.append(c.instance.integer_port(c.integer_outputs) if c.integer_outputs else None)
        for c in self.components:
            conns = [k for k in connections if k.dst == c.instance.name]
            index = []
            for k in conns:
                if k.src not in self._by_name:
                    raise ValueError(f"connection {k}: unknown source instance '{k.src}'")
                col = f"{k.src}.{k.src_var}"
                if col not in self.columns[:self.n_real]:
                    raise ValueError(f"connection {k}: '{k.src_var}' is not a recorded Real output of '{k.src}'")
                j = self.columns.index(col)
                index.append(self.n_real + self._noisy.index(j) if j in self._noisy else j)
            self._in_ports.append(c.instance.real_port([k.dst_var for k in conns]) if conns else None)
            self._in_index.append(np.array(index, dtype=np.intp))
        for k in connections:
            if k.dst not in self._by_name:
                raise ValueError(f"connection {k}: unknown destination instance '{k.dst}'")
        self.columns += ["measured." + self.columns[j].split(".", 1)[1] for j in self._noisy]

    def _reads_from(self, index: int, source: str) -> bool:
        """Whether component ``index`` (in calling order) has an input connected to ``source``."""
        name = self.components[index].instance.name
        return any(k.dst == name and k.src == source for k in self._connections)

    def run(self, stop_time: float, step: float, start_time: float = 0.0,
            progress: Optional[Callable[[int, int], None]] = None, progress_every: int = 2000) -> Record:
        """Run from start_time to stop_time with communication step ``step``.

        Returns the record of every output at t_k, k = 0 .. N - 1 (N = (stop - start) / step);
        on an FMU failure the record holds the steps completed before it.
        """
        if not (step > 0.0 and np.isfinite(step)):
            raise ValueError(f"step: got {step!r}, expected a finite step > 0")
        n = int(round((stop_time - start_time) / step))
        if n < 1 or abs(n * step - (stop_time - start_time)) > 1e-9 * max(1.0, stop_time):
            raise ValueError(f"stop_time - start_time = {stop_time - start_time!r} is not a positive multiple of step = {step!r}")
        data = np.empty((n, len(self.columns)))
        t_grid = time_grid(start_time, step, n)
        h_grid = np.diff(t_grid)
        t_grid = t_grid[:n]
        # the loop works on Python floats and bound methods prepared here, once: per step
        # it only calls (no attribute lookups, no numpy wrappers, no conversions)
        t_list, h_list = t_grid.tolist(), h_grid.tolist()
        values = self.values
        n_real = self.n_real
        take = self._buffer.take
        # per component, in calling order: (inputs or None, do_step, sampled output get or
        # None, early read or None); an integrating component read by a later one in the
        # order (Gauss-Seidel only) is read right after its step: (its columns, get)
        plans = []
        int_reads = []    # (integer port get, first column, last column + 1)
        integrating = []  # output get of the other integrating components (read last in a step)
        early_slices = []  # the early ones' columns, restored to their values at t_k in the row
        saved = np.empty(n_real)
        jacobi = self.coupling == "jacobi"
        col = n_real
        order = [c.instance.name for c in self.components]
        for i, (c, inp, idx, out, ip) in enumerate(zip(self.components, self._in_ports, self._in_index,
                                                       self._out_ports, self._int_ports)):
            feed = (idx, inp.values, inp.set) if inp is not None else None
            a, b = self._slices[i]
            read_later = any(self._reads_from(j, c.instance.name) for j in range(i + 1, len(order)))
            early = (a, b, out.get) if c.integrating and not jacobi and read_later and b > a else None
            plans.append((feed, c.instance.do_step, None if c.integrating else out.get, early))
            if early is not None:
                if self.noise is not None and self.noise.source == c.instance.name:
                    raise ValueError(f"sensor noise on '{c.instance.name}': got a component that later "
                                     "components read within the step (Gauss-Seidel), expected it after its "
                                     "readers in the calling order (the noise is drawn on the values at t_k)")
                early_slices.append((a, b))
            elif c.integrating:
                integrating.append(out.get)
            if ip is not None:
                int_reads.append((ip.get, col, col + len(c.integer_outputs)))
                col += len(c.integer_outputs)
        noisy = bool(self._noisy)
        if noisy:
            n_noisy = len(self._noisy)
            measured = self._buffer[n_real:]
            take_true, noisy_index = values.take, np.array(self._noisy, dtype=np.intp)
            rng = np.random.default_rng(self.noise.seed)
            sigma = self.noise.sigma
            block = None
            n_rec = len(self.columns) - n_noisy  # the measured values' first column
        wall0 = time.perf_counter()
        k = 0
        error = None
        initial = None
        try:
            for out in self._out_ports:  # every output after initialization: the values at t0
                out.get(start_time)
            initial = self.initial_values(start_time)
            for k in range(n):
                t, h = t_list[k], h_list[k]
                if noisy:  # this step's measurement of the source's outputs
                    i = k % NOISE_BLOCK
                    if i == 0:
                        block = sigma * rng.standard_normal((min(NOISE_BLOCK, n - k), n_noisy))
                    take_true(noisy_index, out=measured)
                    measured += block[i]
                if jacobi:  # all inputs from the previous step's outputs, then all steps
                    for feed, _, _, _ in plans:
                        if feed is not None:
                            take(feed[0], out=feed[1])
                            feed[2](t)
                    for _, do_step, _, _ in plans:
                        do_step(t, h)
                    for _, _, get, _ in plans:
                        if get is not None:
                            get(t)
                else:
                    for feed, do_step, get, early in plans:
                        if feed is not None:
                            take(feed[0], out=feed[1])
                            feed[2](t)
                        do_step(t, h)
                        if get is not None:
                            get(t)
                        elif early is not None:
                            a, b, early_get = early
                            saved[a:b] = values[a:b]
                            early_get(t + h)
                row = data[k]
                row[:n_real] = values
                for a, b in early_slices:
                    row[a:b] = saved[a:b]
                for get, a, b in int_reads:
                    row[a:b] = get(t)
                if noisy:
                    row[n_rec:] = measured
                if integrating:
                    t_end = t + h
                    for get in integrating:
                        get(t_end)
                if progress is not None and k % progress_every == 0:
                    progress(k, n)
            k = n
        except FmuCallError as err:
            error = str(err)
        except KeyboardInterrupt:
            error = f"interrupted by the user at t = {t_grid[k]:.6g}"
        wall = time.perf_counter() - wall0
        if progress is not None and error is None:
            progress(k, n)
        warnings = {c.instance.name: c.instance.log.counts.get("warning", 0) for c in self.components}
        return Record(t=t_grid[:k], columns=list(self.columns), data=data[:k], completed=error is None,
                      error=error, wall_s=wall, warnings=warnings, initial=initial)

    def initial_values(self, start_time: float) -> np.ndarray:
        """Every recorded column's value after initialization (the Real outputs already read
        into ``values``), the Integer outputs read now, the measured columns as the true values."""
        row = np.empty(len(self.columns))
        row[:self.n_real] = self.values
        col = self.n_real
        for ip in self._int_ports:
            if ip is not None:
                row[col:col + len(ip.values)] = ip.get(start_time)
                col += len(ip.values)
        row[col:] = self.values[self._noisy] if self._noisy else []
        return row
