"""Plants: the interface (:mod:`rise_cbf.plants.plant_model`), the library's models (:mod:`rise_cbf.plants.models`,
pure numpy) and the FMU facades that wrap any of them (:mod:`plants.fmu`).
"""
