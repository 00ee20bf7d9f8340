"""A test-only hook that moves every library plant's derivative by a few ulps.

Another machine gives other last bits: its libm, its BLAS kernel (OpenBLAS picks one by
CPU) and numpy's SIMD dispatch round differently, and the RISE sign term and the QP's
active-set switches amplify one ulp into visibly different chatter. A record that matches
only where it was made must therefore fail here too. The tests' portability mode
(``docs/developers.md``, "Reproducibility contract") sets ``RISE_CBF_PERTURB_ULPS=k``:
each xdot that a library plant (:class:`~rise_cbf.plants.plant_model.PlantModel`, the paper's
:func:`~rise_cbf.plants.models.paper_example.euler_step`) integrates moves by k ulps per
component (k < 0 moves it the other way), as a different libm would.

It is read once, when this module is imported (an FMU's plant reads it when the host
instantiates it); unset or 0 changes nothing, bit for bit. The native (C) plants do not
read it: a Python plant against a native one then differs the way two machines do.
"""
from __future__ import annotations

import os

import numpy as np

#: The environment variable of the hook.
ENV_VAR = "RISE_CBF_PERTURB_ULPS"

#: Largest |k| accepted: more is no longer "another machine's rounding".
MAX_ULPS = 64


def ulps_from_environment(environ=None) -> int:
    """The number of ulps the hook moves each derivative by (0 when unset).

    Parameters
    ----------
    environ : mapping, optional
        Defaults to ``os.environ``.

    Returns
    -------
    int

    Raises
    ------
    ValueError
        If the variable is set to anything but an integer from -MAX_ULPS to MAX_ULPS.
    """
    text = (os.environ if environ is None else environ).get(ENV_VAR, "").strip()
    if not text:
        return 0
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or abs(value) > MAX_ULPS:
        raise ValueError(f"{ENV_VAR}: got {text!r}, expected an integer from {-MAX_ULPS} to {MAX_ULPS} "
                         f"(the number of ulps by which the plants' derivative is moved; unset for none)")
    return value


#: The hook's setting in this process.
ULPS = ulps_from_environment()


def perturbed(xdot: np.ndarray) -> np.ndarray:
    """``xdot`` moved by :data:`ULPS` ulps per component (``xdot`` itself when ULPS is 0).

    Parameters
    ----------
    xdot : ndarray, shape (n,)

    Returns
    -------
    ndarray, shape (n,)
    """
    if not ULPS:
        return xdot
    xdot = np.asarray(xdot, dtype=float)
    return xdot + ULPS * np.spacing(xdot)
