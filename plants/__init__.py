"""Plant models of the scenarios and their FMU slave classes.

Each scenario has a pure numpy module (the model, testable without FMI) and thin
pythonfmu slave scripts that wrap it.
"""
