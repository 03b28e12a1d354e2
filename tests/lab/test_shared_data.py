"""The lab commands' one line when ../shared/data is absent, and the set loader's None."""

from pathlib import Path

import lab.shared_data as shared_data
from lab.model.datasets import cached_loader


def test_absent_shared_data_is_said_once_with_the_command(monkeypatch, capsys, tmp_path):
    monkeypatch.setattr(shared_data, "SHARED_DATA", tmp_path / "nothing-here")
    assert shared_data.shared_data_or_say("texture_screening") is None
    assert cached_loader(tmp_path, "baseline") is None
    err = capsys.readouterr().err.splitlines()
    assert err == [f"texture_screening: {shared_data.ABSENT}", f"baseline: {shared_data.ABSENT}"]


def test_present_shared_data_is_returned_silently(monkeypatch, capsys, tmp_path):
    monkeypatch.setattr(shared_data, "SHARED_DATA", tmp_path)
    assert shared_data.shared_data_or_say("texture_screening") == Path(tmp_path)
    assert capsys.readouterr().err == ""
