"""Native (C) controller FMU: the RISE observer + CBF-QP filter without Python at run time.

:mod:`rise_cbf.native_controller.generate` traces a system description with CasADi SX symbols
and writes the system-specific C (f, g, B, dB/dx, ...), the variable tables taken from
the Python FMU's model description, and copies the hand-written filter (``c/filter.c``:
observer, bound, monitor; ``c/qp.c``: the dense QP; ``c/controller_hooks.c``: the filter's
hooks for the FMI glue, :mod:`fmi_glue`). ``harness/build/native_controller.py`` adds the
glue of the FMI version it builds, compiles and zips them.
"""
