"""The subcommands of ``rise-cbf``: :mod:`rise_cbf.harness.cli` parses the arguments and imports the
module of the command given (one import, at dispatch), so that each command's
dependencies load only when it runs."""
