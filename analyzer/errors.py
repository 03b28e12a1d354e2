"""The analyzer's typed errors: each says in one line what is wrong and with what.

The CLI prints ``str(error)`` and exits with the error's ``exit_code``; it never shows a
traceback for these.  Exit status of ``python -m analyzer``:

0  done: every frame analysed, every output complete (also after SIGINT/SIGTERM)
1  an operating-system error: an output that cannot be written (`OutputError`: a full disk, a vanished
   folder; what was written before stays readable), an output folder that cannot be made
2  a bad flag or environment variable (`ConfigError`), a recording that exists under --no-overwrite
3  the source cannot be opened or read (`SourceError`)
4  no neutral face where one was asked for (`NeutralError`)
5  --connect/--publish: the session was not streamed (`StreamError`): the synthesizer refused it for
   good, or no frame reached one (every answer BUSY, or none listening); the analysis, the
   recording and the CSV are complete all the same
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


class OutputError(AnalyzerError):
    """An output (the CSV, the recording) cannot be written: a full disk, a vanished folder.  What was
    written before stays readable (both are flushed per frame)."""

    exit_code = 1


class StreamError(AnalyzerError):
    """The session was not streamed: refused by the synthesizer, or no synthesizer reached."""

    exit_code = 5
