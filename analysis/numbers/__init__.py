"""The numbers: loading a study's tables, per-run scores, intervals, tests, the report's one
family of tests and its correction, the claims' tests and verdicts, coverage simulations,
the importers and the export of scores. Nothing here imports :mod:`analysis.writing`."""
