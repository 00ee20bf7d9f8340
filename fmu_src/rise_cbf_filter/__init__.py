"""RISE-based disturbance observer and CBF-QP safety filter, pure numpy.

This package is the method layer: no FMI in it. The controller FMUs carry it in their
``resources/`` folder; their facades (:mod:`rise_cbf_fmu`, beside this package) are thin
layers over :class:`~rise_cbf.rise_cbf_filter.safety_filter.SafetyFilter`.

Reference: Isaly, Patil, Sweatland, Sanfelice, Dixon, "Adaptive Safety with a
RISE-Based Disturbance Observer" (equation numbers in docstrings are the paper's).
"""
from .config import ConfigError, FilterConfig, Mode, BoundForm
from .observer import RiseObserver
from .rates import convergence_rate, required_beta, gain_condition_met, estimate_derivative_bounds
from .bounds import disturbance_bound, chi
from .barrier import Barrier, BoxBarrier, LinearGamma
from .input_constraints import InputConstraints, BoxInputConstraints, LinearInputConstraints
from .qp import QPStatus, QPResult, SafetyQP, QPFailedError, QPDataError
from .safety_filter import SafetyFilter, NonFiniteInputError, InputRangeError, StepTimingError, \
    ComputedValueError, StepRefusedError, Fault
from .secondary_model import MlpModel

__all__ = [
    "ConfigError", "FilterConfig", "Mode", "BoundForm", "RiseObserver",
    "convergence_rate", "required_beta", "gain_condition_met", "estimate_derivative_bounds",
    "disturbance_bound", "chi", "Barrier", "BoxBarrier", "LinearGamma",
    "InputConstraints", "BoxInputConstraints", "LinearInputConstraints",
    "QPStatus", "QPResult", "SafetyQP", "QPFailedError", "QPDataError", "SafetyFilter", "NonFiniteInputError",
    "InputRangeError", "StepTimingError", "ComputedValueError", "StepRefusedError", "Fault",
    "MlpModel",
]
