"""The analyzer's typed errors: each says in one line what is wrong and with what.

The CLI prints ``str(error)`` and exits non-zero; it never shows a traceback for these.
"""

from __future__ import annotations


class AnalyzerError(Exception):
    """Base of every error the analyzer reports to its user as one line."""

    exit_code = 2


class SourceError(AnalyzerError):
    """A video source cannot be opened or read (missing device, unreadable file, no video stream)."""

    exit_code = 3


class NeutralError(AnalyzerError):
    """No neutral face could be found where one was asked for."""

    exit_code = 4


class ConfigError(AnalyzerError):
    """A flag or environment variable has a value that cannot work."""

    exit_code = 2
