"""What ``paper``, ``run``, ``matrix`` and ``sweep`` share about the sampled loop: the
controller's bound form, sensor noise, ``--set`` overrides typed by the FMU, the verdict
on the plant's true state, and the monitor's figures.

Bound and input delay
---------------------
``--bound`` sets the controller's ``bound_form``. The sampled bound measures the last
interval's disturbance from the state increment and must know which input was applied
over it: ``input_delay`` = 0 under Gauss-Seidel coupling (the plant applies u_k over
[t_k, t_k+1)), 1 under Jacobi coupling (our master with ``coupling="jacobi"``, and
libcosim and ecos always: the plant applies u_{k-1}). The harness sets it from the coupling when
the bound in use is 'sampled' and the user did not ``--set input_delay``; the paper's
forms keep the FMU's value (0), so their results stay as they were.

Sensor noise
------------
``--sensor-noise SIGMA`` (with ``--noise-seed``) adds N(0, SIGMA^2) to every value the
plant sends to another component, independently per state component and per step, drawn
once per step and per plant output, so the tracker and the controller read the same
noisy measurement (one sensor). See :class:`rise_cbf.harness.engines.master.SensorNoise`. The plant's own
state is untouched, and the safety verdict is B evaluated on it (:func:`true_barrier`),
not the controller's ``B[i]`` outputs, which are at the state the controller used (the
measured one, or its one-step prediction when the input is delayed).

The controller's ``noise_bound`` (a bound on ||x_measured - x_true|| the sampled bound
accounts for) is set to ``4 SIGMA sqrt(n)`` unless the user sets it. For e ~ N(0,
SIGMA^2 I_n), ||e||^2 / SIGMA^2 is chi-square with n degrees of freedom: E||e|| <= SIGMA
sqrt(n), and by Gaussian concentration (||.|| is 1-Lipschitz) P(||e|| > SIGMA (sqrt(n) +
s)) <= exp(-s^2 / 2). With s = 3 sqrt(n): P(||e|| > 4 SIGMA sqrt(n)) <= exp(-4.5 n),
and exactly P = 6.3e-5 for n = 1, 1.3e-7 for n = 2 (exp(-16)), 1e-10 for n = 3. Gaussian
noise is unbounded, so no finite bound is certain: this one is exceeded at about one
sample in 10^7 for the paper's n = 2 (an expected 0.06 samples in a 50 s run at h = 1e-4),
rarely enough that the bound's other margins cover it, and it stays proportional to the
typical size SIGMA sqrt(n) rather than growing with the horizon.

``--set NAME=VALUE``
--------------------
Values are typed by the FMU's model description (:func:`typed_settings`): a Real
variable gets a float even for ``beta=2`` (libcosim drops an Integer binding for a Real
variable), an Integer an int, a Boolean true/false, a String the text. After
initialization every bound parameter is read back from the FMU and compared
(:func:`rise_cbf.harness.fmi.parameters.check_parameters`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Optional, Sequence

import numpy as np
from fmpy import read_model_description

from rise_cbf.harness.engines.master import SensorNoise
from rise_cbf.harness.fmi.arrays import STRUCTURAL, expand_array_settings, flat_variables
from rise_cbf.harness.runs.arguments import BOUNDS

#: noise_bound = NOISE_SIGMAS * sigma * sqrt(n) (module docstring).
NOISE_SIGMAS = 4.0
#: Parameters the harness sets itself from the options (reported in the summaries).
DERIVED = ("bound_form", "input_delay", "noise_bound")

_REAL = ("Real", "Float64", "Float32")
_INTEGER = ("Integer", "Int32", "Int64", "Int16", "Int8", "UInt32", "UInt64", "UInt16", "UInt8", "Enumeration")


class SettingError(ValueError):
    """A ``--set``, ``--bound`` or noise option that cannot be applied (before any run)."""


@dataclass(frozen=True)
class LoopSettings:
    """The sampled-loop options of one run.

    Attributes
    ----------
    bound : str, optional
        The controller's ``bound_form``; the case's or FMU's own when None.
    sensor_noise : float
        Standard deviation of the Gaussian noise on what the plant sends (0: none).
    noise_seed : int
        Seed of the noise.
    """

    bound: Optional[str] = None
    sensor_noise: float = 0.0
    noise_seed: int = 0

    def __post_init__(self):
        if self.bound is not None and self.bound not in BOUNDS:
            raise SettingError(f"--bound: got {self.bound!r}, expected one of {', '.join(BOUNDS)}")
        s = self.sensor_noise
        if isinstance(s, bool) or not isinstance(s, (int, float)) or not math.isfinite(s) or s < 0:
            raise SettingError(f"--sensor-noise: got {s!r}, expected a finite standard deviation >= 0")
        if isinstance(self.noise_seed, bool) or not isinstance(self.noise_seed, int) or self.noise_seed < 0:
            raise SettingError(f"--noise-seed: got {self.noise_seed!r}, expected an integer >= 0")

    @property
    def noisy(self) -> bool:
        return self.sensor_noise > 0.0

    def check_tool(self, tool: str) -> None:
        """Refuse noise with libcosim or ecos: they couple the FMUs themselves, our master cannot add noise there."""
        if self.noisy and tool in ("libcosim", "ecos"):
            raise SettingError(f"--sensor-noise {self.sensor_noise:g} with --tool {tool}: {tool} passes the "
                               "values between the FMUs itself, so the harness cannot add noise to them; use --tool "
                               f"fmpy (with --coupling jacobi for {tool}'s semantics)")

    def noise(self, source: str = "plant"):
        """The master's :class:`rise_cbf.harness.engines.master.SensorNoise`, or None without noise (sigma = 0
        runs exactly as no noise)."""
        if not self.noisy:
            return None
        return SensorNoise(float(self.sensor_noise), int(self.noise_seed), source)


def noise_bound(sigma: float, n: int) -> float:
    """The bound on ||x_measured - x_true|| for N(0, sigma^2 I_n) noise (module docstring)."""
    return NOISE_SIGMAS * float(sigma) * math.sqrt(n)


def input_delay_for(coupling: str) -> int:
    """Samples between the controller's output and its use by the plant under ``coupling``."""
    return 1 if coupling == "jacobi" else 0


# --- --set NAME=VALUE -----------------------------------------------------------------

def parse_settings(texts: Optional[Sequence[str]], option: str = "--set") -> dict:
    """``["beta=2", ...]`` -> ``{"beta": "2"}`` (untyped: :func:`typed_settings` types them)."""
    out = {}
    for text in texts or ():
        name, sep, value = text.partition("=")
        name = name.strip()
        if not sep or not name:
            raise SettingError(f"{option}: got {text!r}, expected NAME=VALUE")
        if name in out and out[name] != value:
            raise SettingError(f"{option}: got {name} twice ({out[name]!r} and {value!r}), expected it once")
        out[name] = value
    return out


def parameter_types(md) -> dict:
    """{name: FMI type} of the parameters of a model description (fmpy ModelDescription)."""
    return {v.name: v.type for v in md.modelVariables if v.causality == "parameter"}


def convert_value(name: str, value, fmi_type: str, option: str = "--set"):
    """``value`` (text from the command line, or a Python value) as a ``fmi_type`` value."""
    what = f"{option} {name}"
    text = value.strip() if isinstance(value, str) else None
    if fmi_type in _REAL:
        try:
            if isinstance(value, bool):
                raise ValueError
            number = float(text if text is not None else value)
        except (TypeError, ValueError):
            raise SettingError(f"{what}: got {value!r}, expected a number ({name} is a {fmi_type} parameter)") from None
        if not math.isfinite(number):
            raise SettingError(f"{what}: got {value!r}, expected a finite number ({name} is a {fmi_type} parameter)")
        return number
    if fmi_type in _INTEGER:
        try:
            if isinstance(value, bool):
                raise ValueError
            number = float(text if text is not None else value)
            if not number.is_integer():
                raise ValueError
        except (TypeError, ValueError, OverflowError):
            raise SettingError(f"{what}: got {value!r}, expected an integer ({name} is an {fmi_type} "
                               "parameter)") from None
        return int(number)
    if fmi_type == "Boolean":
        if isinstance(value, bool):
            return value
        words = {"true": True, "false": False, "1": True, "0": False}
        if text is None or text.lower() not in words:
            raise SettingError(f"{what}: got {value!r}, expected true or false ({name} is a Boolean parameter)")
        return words[text.lower()]
    if fmi_type == "String":
        if not isinstance(value, str):
            raise SettingError(f"{what}: got {value!r}, expected a word ({name} is a String parameter)")
        return value
    raise SettingError(f"{what}: {name} is a {fmi_type} parameter, expected Real, Integer, Boolean or String")


def typed_settings(raw: Mapping, types: Mapping, fmu: str, option: str = "--set") -> dict:
    """``raw`` ({name: text or value}) typed by ``types`` ({name: FMI type}, see
    :func:`parameter_types`); unknown names are refused with the candidates."""
    out = {}
    for name, value in raw.items():
        if name not in types:
            raise SettingError(f"{option} {name}: got an unknown name, expected a parameter of {fmu}: one of "
                               + ", ".join(sorted(types)))
        out[name] = convert_value(name, value, types[name], option)
    return out


def plant_settings(raw: Mapping, md, fmu: str, option: str = "--plant-set") -> dict:
    """``--plant-set`` values ({name: text or value}) typed by the plant's model description
    (fmpy ModelDescription ``md``): its parameters and, FMI 3, its structural parameters and
    arrays, a whole array given as ``A="0 1 -2 -0.6"`` or ``A="[0, 1, -2, -0.6]"`` (set as its
    elements ``A[1]`` .. ``A[4]``), sized by the structural parameters set with it
    (:func:`rise_cbf.harness.fmi.arrays.expand_array_settings`).

    Raises
    ------
    SettingError
        An unknown name, a wrong type, or a wrong number of values (``got 3 values, expected 4
        (A is 2 x 2 (n x n))``).
    """
    try:
        expanded = expand_array_settings(raw, md, option)
        by_name = {v.name: v for v in md.modelVariables}
        structural = {k: convert_value(k, v, by_name[k].type, option) for k, v in expanded.items()
                      if k in by_name and by_name[k].causality == STRUCTURAL}
        variables = flat_variables(md, structural)
    except SettingError:
        raise
    except ValueError as err:
        raise SettingError(str(err)) from None
    types = {name: v.type for name, v in variables.items() if v.causality in ("parameter", STRUCTURAL)}
    return typed_settings(expanded, types, fmu, option)


def controller_parameters(base: Mapping, user: Mapping, settings: LoopSettings, types: Mapping,
                          starts: Mapping, coupling: str, n_measured: int, fmu: str) -> dict:
    """The controller's parameter overrides of one run: ``base`` (the case's or scenario's),
    the user's ``--set`` (typed by ``types``), then what the harness derives.

    Parameters
    ----------
    base : mapping
        Overrides the case or scenario brings (already typed).
    user : mapping
        ``--set`` values, text or typed.
    settings : LoopSettings
    types, starts : mapping
        {name: FMI type} and {name: start value} of the controller FMU's parameters.
    coupling : str
        The coupling of the run ('gauss-seidel' or 'jacobi').
    n_measured : int
        How many plant values the controller measures (the state dimension).
    fmu : str
        Its name, for messages.

    Returns
    -------
    dict
        ``base`` updated with the user's values, ``bound_form`` from ``--bound``,
        ``input_delay`` from the coupling when the bound in use is 'sampled' (and the user
        did not set it), and ``noise_bound`` from the noise (when the FMU has it and the
        user did not set it).
    """
    user = typed_settings(user, types, fmu)
    if settings.bound is not None and "bound_form" in user and user["bound_form"] != settings.bound:
        raise SettingError(f"--bound {settings.bound} and --set bound_form={user['bound_form']}: got two bound "
                           "forms, expected one")
    params = dict(base)
    params.update(user)
    if settings.bound is not None:
        if "bound_form" not in types:
            raise SettingError(f"--bound {settings.bound}: {fmu} has no bound_form parameter")
        params["bound_form"] = settings.bound
    bound = params.get("bound_form", starts.get("bound_form"))
    if bound == "sampled" and "input_delay" not in user and "input_delay" in types:
        params["input_delay"] = input_delay_for(coupling)
    if settings.noisy and "noise_bound" not in user and "noise_bound" in types:
        params["noise_bound"] = noise_bound(settings.sensor_noise, n_measured)
    return {k: convert_value(k, v, types[k], "parameter") if k in types else v for k, v in params.items()}


def fmu_parameters(path) -> tuple:
    """({name: FMI type}, {name: typed start value}) of an FMU file's parameters."""
    md = read_model_description(str(path), validate=False)
    types = parameter_types(md)
    starts = {}
    for v in md.modelVariables:
        if v.causality == "parameter" and v.start is not None:
            try:
                starts[v.name] = convert_value(v.name, v.start, v.type, "start")
            except SettingError:
                starts[v.name] = v.start
    return types, starts


# --- verdict on the true state, monitor ------------------------------------------------

def true_barrier(record, system, state_names: Sequence[str], params: Mapping, prefix: str = "plant") -> np.ndarray:
    """B_i(t_k, x_k) from the plant's recorded state (N, r): the ground truth of the
    safety verdict (the controller's ``B[i]`` are at the state it used: measured, or predicted)."""
    x = np.stack([record.column(f"{prefix}.{v}") for v in state_names], axis=1)
    p = system.bound_params({k: v for k, v in params.items() if k in system.params})
    if len(x) == 0:
        return np.zeros((0, 0))
    return np.stack([system.barrier_value(xk, p, float(t)) for t, xk in zip(record.t, x)])


def _column(record, name: str):
    try:
        return record.column(name)
    except KeyError:
        return None


def monitor_summary(record, prefix: str = "controller") -> dict:
    """The online monitor's figures over a run; None for an output the FMU lacks.

    Keys: ``monitor_trips`` (last value of ``monitor_trips``), ``guarantee_lost_fraction``
    (share of samples with ``guarantee`` = 0), ``mean_d_ub``, ``max_d_ub``,
    ``mean_d_residual``, ``max_d_residual``.
    """
    out = {}
    trips = _column(record, f"{prefix}.monitor_trips")
    out["monitor_trips"] = int(trips[-1]) if trips is not None and len(trips) else None
    guarantee = _column(record, f"{prefix}.guarantee")
    out["guarantee_lost_fraction"] = (float(np.mean(guarantee == 0)) if guarantee is not None and len(guarantee)
                                      else None)
    for key, name in (("d_ub", "d_ub"), ("d_residual", "d_residual")):
        values = _column(record, f"{prefix}.{name}")
        ok = values is not None and len(values) > 0
        out[f"mean_{key}"] = float(np.mean(values)) if ok else None
        out[f"max_{key}"] = float(np.max(values)) if ok else None
    return out


def settings_summary(settings: LoopSettings, parameters: Mapping, step: float) -> dict:
    """The summary keys of the options: ``bound``, ``sensor_noise``, ``noise_seed``,
    ``noise_bound``, ``input_delay``, ``step`` (None for a parameter the FMU lacks)."""
    def number(key, kind):
        v = parameters.get(key)
        return None if v is None else kind(v)

    return {"bound": parameters.get("bound_form"), "sensor_noise": float(settings.sensor_noise),
            "noise_seed": int(settings.noise_seed) if settings.noisy else None,
            "noise_bound": number("noise_bound", float), "input_delay": number("input_delay", int),
            "step": float(step)}


def loop_from_args(args) -> LoopSettings:
    """The :class:`LoopSettings` of parsed arguments (see :func:`rise_cbf.harness.runs.arguments.add_loop_arguments`)."""
    return LoopSettings(getattr(args, "bound", None), float(getattr(args, "sensor_noise", 0.0) or 0.0),
                        int(getattr(args, "noise_seed", 0) or 0))
