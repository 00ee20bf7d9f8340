"""The controller FMU facades over the method (:mod:`rise_cbf_filter`): the FMI-independent
variables and step (:mod:`~rise_cbf.rise_cbf_fmu.controller_core`), the pythonfmu (FMI 2) and
pythonfmu3 (FMI 3) slaves, and the guard against pythonfmu 0.7's lost references.
"""
