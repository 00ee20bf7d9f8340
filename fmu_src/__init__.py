"""rise_cbf: a RISE disturbance observer plus a CBF-QP safety filter, packaged as FMUs.

The one top-level import package of the project. Its subpackages, by concern (imports only go
down this list; ``tests/test_import_graph.py`` checks it):

* :mod:`rise_cbf.harness`: builds the FMUs, couples them with plant FMUs, computes the
  verdicts; the command line is :mod:`rise_cbf.harness.cli` (console script ``rise-cbf``);
* :mod:`rise_cbf.scenarios` and :mod:`rise_cbf.plants`: the library's scenarios and plants;
* :mod:`rise_cbf.rise_cbf_fmu`: the Python controller FMU facades;
* :mod:`rise_cbf.native_controller`, :mod:`rise_cbf.native_plant`, :mod:`rise_cbf.fmi_glue`:
  the native (C) FMUs' sources;
* :mod:`rise_cbf.rise_cbf_filter`: the method (observer, bounds, barrier, QP), with no FMI in it;
* :mod:`rise_cbf.fmi_units`, :mod:`rise_cbf.fmi_guard`, :mod:`rise_cbf.fmi_namespace`,
  :mod:`rise_cbf.casadi_trace`: the dependency-free modules the FMUs bundle, and the tracing.

This file is bundled into every Python FMU as the root of its private copy (see
:mod:`rise_cbf.fmi_namespace`), so it imports nothing.
"""
