"""lab.model.datasets: a photo set measured by the shipped analyzer, cached per measurement."""

import csv
from pathlib import Path

from lab.model.datasets import Photo, PhotoSet, analysed_csv
from protocol.asset_dir import asset_path


def test_a_trial_s_flags_are_measured_and_cached_apart(tmp_path):
    face = Path(asset_path("single_face.jpg"))
    photos = PhotoSet("one", (Photo(face, "happiness", "s1", ()),))
    plain = analysed_csv(photos, "generic", tmp_path)
    mirrored = analysed_csv(photos, "generic", tmp_path, flags=("--mirror",))
    assert mirrored != plain and mirrored.is_file() and plain.is_file()  # neither cleans the other away
    assert mirrored.name.startswith("generic+mirror-") and plain.name.startswith("generic-")
    assert analysed_csv(photos, "generic", tmp_path) == plain  # read from the cache, not measured again
    [a], [b] = (list(csv.DictReader(p.open())) for p in (mirrored, plain))
    assert a.keys() == b.keys() and a["fap_53"] != b["fap_53"]  # measured two ways
