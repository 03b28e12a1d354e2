"""Per-frame CSV files that always end on a whole row: the analyzer's ``--csv`` and the
synthesizer's ``<session>.faps.csv`` and Live Link Face CSV.

Each row goes to the OS in one write as it is made, so a killed process loses no row it wrote.
A full disk can still cut a row short (the OS takes what fits): the row is then cut off again
(truncating needs no space) and the error raised names the file, so a reader of the CSV never
meets half a row, whatever stopped its writer.  `csv` formats each row; this module only decides
how it reaches the file.
"""

from __future__ import annotations

import contextlib
import csv
import io
import os
from collections.abc import Sequence
from pathlib import Path


class RowFile:
    """A CSV file written whole rows at a time; ``columns`` is its first row."""

    def __init__(self, path: str | os.PathLike, columns: Sequence[object]):
        self.path = Path(path)
        self._line = io.StringIO()
        self._csv = csv.writer(self._line)
        self._file = open(self.path, "wb", buffering=0)
        self._size = 0  # bytes of whole rows
        self.write(columns)

    def write(self, row: Sequence[object]) -> None:
        """Write one row; OSError (naming the file) if it cannot be, the file then ending on the row before."""
        self._line.seek(0)
        self._line.truncate()
        self._csv.writerow(row)
        line = self._line.getvalue().encode()
        data = memoryview(line)
        try:
            while data:  # a raw write may be short
                data = data[self._file.write(data):]
        except OSError as exc:
            with contextlib.suppress(OSError):  # a device (/dev/full) cannot be truncated: nothing to cut
                os.truncate(self._file.fileno(), self._size)
            raise OSError(exc.errno, exc.strerror, str(self.path)) from None
        self._size += len(line)

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()

    @property
    def closed(self) -> bool:
        return self._file.closed
