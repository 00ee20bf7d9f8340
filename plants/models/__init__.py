"""The library's plant models (pure numpy, no FMI), each a :class:`~rise_cbf.plants.plant_model.PlantModel`."""
