"""The --stats-json file: whole or not at all, its folder made, JSON with one trailing newline."""

import errno
import json
import os
from pathlib import Path

import pytest

from protocol.stats_json import write_stats_json


def test_writes_indented_json_into_a_new_folder(tmp_path):
    path = tmp_path / "new" / "folder" / "stats.json"
    write_stats_json(path, {"frames": 3, "stage_ms": {"render": 1.5}})
    text = path.read_text()
    assert json.loads(text) == {"frames": 3, "stage_ms": {"render": 1.5}}
    assert text.endswith("}\n") and "\n  " in text
    assert os.listdir(path.parent) == ["stats.json"]  # no temporary file left


def test_a_full_disk_leaves_the_old_file_whole(tmp_path, monkeypatch):
    path = tmp_path / "stats.json"
    write_stats_json(path, {"frames": 1})
    real_write_text = Path.write_text

    def half_then_full(self, text, *args, **kwargs):  # the disk fills halfway through the file
        real_write_text(self, text[: len(text) // 2], *args, **kwargs)
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Path, "write_text", half_then_full)
    with pytest.raises(OSError, match="No space"):
        write_stats_json(path, {"frames": 2, "fps": 30.0})
    monkeypatch.undo()
    assert json.loads(path.read_text()) == {"frames": 1}
    assert os.listdir(tmp_path) == ["stats.json"]
