"""Co-simulation harness: builds the FMUs, couples them in an fmpy master loop,
computes the verdicts (safety, identification, gain condition, QP health) and writes
reports. The CLI is :mod:`rise_cbf.harness.cli` (console script ``rise-cbf``)."""
