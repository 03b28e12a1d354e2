"""protocol.row_files: per-frame CSVs end on a whole row whatever stops their writer."""

import csv
import errno

import pytest

from protocol.row_files import RowFile


class FillsUp:
    """A file on a disk that fills up on the n-th write: half of it goes in, then ENOSPC."""

    def __init__(self, raw, n):
        self.raw, self.n, self.writes = raw, n, 0

    def write(self, data):
        self.writes += 1
        if self.writes == self.n:
            self.raw.write(data[:len(data) // 2])
            raise OSError(errno.ENOSPC, "No space left on device")
        return self.raw.write(data)

    def __getattr__(self, name):
        return getattr(self.raw, name)


def test_rows_reach_the_file_as_they_are_written(tmp_path):
    path = tmp_path / "a.csv"
    rows = RowFile(path, ["frame", "p"])
    rows.write([0, "0.5"])
    assert list(csv.reader(path.open())) == [["frame", "p"], ["0", "0.5"]]  # before any close
    rows.close()
    assert rows.closed


def test_a_row_the_disk_cuts_short_is_cut_off_and_the_error_names_the_file(tmp_path):
    path = tmp_path / "a.csv"
    rows = RowFile(path, ["frame", "name", "p"])
    rows._file = FillsUp(rows._file, n=3)
    rows.write([0, "calm", "0.166667"])
    rows.write([1, "a, quoted \"name\"", "0.2"])
    with pytest.raises(OSError) as failed:
        rows.write([2, "x" * 200, "0.3"])
    assert failed.value.errno == errno.ENOSPC and failed.value.filename == str(path)
    rows.close()
    assert list(csv.reader(path.open(newline=""))) == [["frame", "name", "p"], ["0", "calm", "0.166667"],
                                                     ["1", "a, quoted \"name\"", "0.2"]]
    assert path.read_bytes().endswith(b"\r\n")


def test_the_bytes_are_the_csv_module_s(tmp_path):
    """The same file as csv.writer on a text file opened with newline="" gives (what readers expect)."""
    row = [1, "é, \"q\"", 2.5, None, ""]
    ours, theirs = tmp_path / "ours.csv", tmp_path / "theirs.csv"
    r = RowFile(ours, ["a", "b", "c", "d", "e"])
    r.write(row)
    r.close()
    with theirs.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["a", "b", "c", "d", "e"])
        w.writerow(row)
    assert ours.read_bytes() == theirs.read_bytes()
