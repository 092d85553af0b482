"""The one exception type the analysis raises for bad input."""

from __future__ import annotations


class AnalysisError(ValueError):
    """Bad input (a file, a column, an option). The message is one line that names the bad
    value and, where there is a fixed set, the valid choices. The CLI prints it as
    ``error: <message>`` and exits with status 2."""
