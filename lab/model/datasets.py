"""The labelled photo sets the model is learned from and measured on, as FAP tables.

Three sets of ``../shared/data`` (`lab.shared_data`), each photo with its label, its person and
the same person's calm photos to measure it against:

* ``tcce``: tcce_dev (625 photos, 15 performers).  Label: the observers' majority
  (``observer_max_label``) for a posed expression, "neutral" for a calm photo; soft label: the
  observers' shares.  Own neutral: the performer's calm photos (a calm photo: the others).
* ``ckplus``: CK+ - the faces128 apex crops (against the same sequence's neutral crop, else
  the subject's first) and the last frame of each complete sequence (against its first);
  a neutral crop against another neutral crop of the same subject.  Contempt is left out.
* ``yale``: yalefaces (neutral, happiness, sadness, surprise), against the subject's
  "normal" photo.
* ``wild``: wild_stills (in-the-wild news and film crops, at most two per person, noisy labels;
  contempt left out).  No calm photo of anyone, so generic neutral only; never learned from
  (`lab.model.heldout.EVALUATION_ONLY`): the one set of faces no choice of the model has seen.

Each set is run through the shipped analyzer once per neutral mode, exactly as a user would
(``python -m analyzer DIR --stills --no-model`` with ``--neutral-map`` for "own" or
``--neutral generic``), over a folder of links to the photos, and its CSV is cached in
``<cache>/<set>/`` under a key of the photos' bytes, the map and the analyzer's code (the
model is not part of it: ``--no-model`` FAPs do not depend on it).
"""

from __future__ import annotations

import csv
import hashlib
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lab.model.data import NEUTRAL, DataError, FapTable, read_fap_csv
from protocol.asset_dir import PROJECT_ROOT
from protocol.vocabulary import EXPRESSIONS

MODES = ("own", "generic")
TIMEOUT_S = 3600


@dataclass(frozen=True)
class Photo:
    path: Path
    label: str  # one of EXPRESSIONS, or "neutral" (a calm photo)
    subject: str
    neutrals: tuple[Path, ...]  # the same person's calm photos to measure against; () = none
    soft: tuple[float, ...] | None = None  # observers' shares over EXPRESSIONS (tcce)


@dataclass(frozen=True)
class PhotoSet:
    name: str
    photos: tuple[Photo, ...]

    def by_name(self) -> dict[str, Photo]:
        """Photos by the name of their link in the staging folder (`link_name`)."""
        return {link_name(p.path): p for p in self.photos}


def link_name(path: Path) -> str:
    """A photo's file name in the staging folder: its last three path parts, so that a CK+ crop
    and the sequence frame it was cut from (the same file name) do not collide."""
    return "__".join(path.parts[-3:])


def _tsv(path: Path) -> list[dict[str, str]]:
    try:
        with open(path, newline="") as f:
            return list(csv.DictReader(f, delimiter="\t"))
    except OSError as exc:
        raise DataError(f"{path}: cannot read ({exc.strerror or exc})") from None


def tcce_photos(root: Path) -> PhotoSet:
    folder = root / "tcce_dev"
    rows = _tsv(folder / "labels_all.tsv")
    calm: dict[str, list[Path]] = defaultdict(list)
    for r in rows:
        if r["posed_label"] == NEUTRAL:
            calm[r["performer"]].append(folder / r["path"])
    photos = []
    for r in rows:
        path = folder / r["path"]
        if r["posed_label"] == NEUTRAL:
            photos.append(Photo(path, NEUTRAL, r["performer"], tuple(p for p in calm[r["performer"]] if p != path)))
        elif r["observer_max_label"] in EXPRESSIONS:
            soft = tuple(float(r[f"prop_{e}"]) for e in EXPRESSIONS)
            photos.append(Photo(path, r["observer_max_label"], r["performer"], tuple(calm[r["performer"]]), soft))
    return PhotoSet("tcce", tuple(photos))


def ckplus_photos(root: Path) -> PhotoSet:
    crops = root / "ckplus_dev" / "faces128"
    rows = _tsv(crops / "labels.tsv")
    seq_neutral: dict[str, Path] = {}
    subj_neutral: dict[str, list[Path]] = defaultdict(list)
    for r in rows:
        if r["label"] == NEUTRAL:
            seq_neutral.setdefault(r["sequence"], crops / r["path"])
            subj_neutral[r["subject"]].append(crops / r["path"])
    photos = []
    for r in rows:
        path = crops / r["path"]
        if r["label"] == NEUTRAL:
            others = [p for p in subj_neutral[r["subject"]] if p != path]
            photos.append(Photo(path, NEUTRAL, r["subject"], tuple(others[:1])))
        elif r["label"] in EXPRESSIONS:
            ref = seq_neutral.get(r["sequence"]) or (subj_neutral[r["subject"]] or [None])[0]
            photos.append(Photo(path, r["label"], r["subject"], (ref,) if ref else ()))
    seqs = root / "ckplus_dev" / "sequences"
    frames: dict[str, list[dict]] = defaultdict(list)
    for r in _tsv(seqs / "labels.tsv"):
        frames[r["sequence"]].append(r)
    for name, rs in sorted(frames.items()):
        rs.sort(key=lambda r: int(r["frame_index"]))
        if rs[-1]["label"] in EXPRESSIONS:
            photos.append(Photo(seqs / rs[-1]["path"], rs[-1]["label"], rs[-1]["subject"], (seqs / rs[0]["path"],)))
    return PhotoSet("ckplus", tuple(photos))


def yale_photos(root: Path) -> PhotoSet:
    folder = root / "yalefaces"
    rows = _tsv(folder / "labels.tsv")
    calm = {r["subject"]: folder / r["path"] for r in rows if r["label"] == NEUTRAL}
    photos = [Photo(folder / r["path"], r["label"], r["subject"],
                    () if r["label"] == NEUTRAL or r["subject"] not in calm else (calm[r["subject"]],))
              for r in rows if r["label"] in EXPRESSIONS or r["label"] == NEUTRAL]
    return PhotoSet("yale", tuple(photos))


def wild_photos(root: Path) -> PhotoSet:
    folder = root / "wild_stills"
    photos = [Photo(folder / r["path"], r["label"], _person(Path(r["path"]).stem), ())
              for r in _tsv(folder / "labels.tsv") if r["label"] in EXPRESSIONS or r["label"] == NEUTRAL]
    return PhotoSet("wild", tuple(photos))


def _person(stem: str) -> str:
    """``Colin_Powell_0030`` -> ``Colin_Powell``: the set's file names are the person and a number."""
    name, _, number = stem.rpartition("_")
    return name if name and number.isdigit() else stem


PHOTO_SETS = {"tcce": tcce_photos, "ckplus": ckplus_photos, "yale": yale_photos, "wild": wild_photos}


def fap_code_version() -> str:
    """Hash of what the analyzer's ``--no-model`` FAPs depend on: analyzer/ and protocol/
    without protocol/model/ (the expression model does not change a measured FAP)."""
    h = hashlib.sha256()
    files = sorted(p for pkg in ("analyzer", "protocol") for p in (PROJECT_ROOT / pkg).rglob("*")
                   if p.is_file() and p.suffix in {".py", ".tsv", ".json", ".obj"} and "__pycache__" not in p.parts
                   and not (pkg == "protocol" and "model" in p.relative_to(PROJECT_ROOT).parts[1:2]))
    for p in files:
        h.update(str(p.relative_to(PROJECT_ROOT)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:12]


def stage_photos(photo_set: PhotoSet, folder: Path) -> tuple[Path, Path, str]:
    """A flat folder of links to every photo and neutral, the own-neutral map (TSV, names
    relative to it), and a hash of all their bytes."""
    photos_dir = folder / "photos"
    photos_dir.mkdir(parents=True, exist_ok=True)
    h = hashlib.sha256()
    every = sorted({p for ph in photo_set.photos for p in (ph.path, *ph.neutrals)})
    names = [link_name(p) for p in every]
    if len(set(names)) != len(names):
        raise DataError(f"{photo_set.name}: two photos share a link name")
    for p, name in zip(every, names):
        link = photos_dir / name
        if not link.is_symlink() or link.resolve() != p.resolve():
            link.unlink(missing_ok=True)
            link.symlink_to(p.resolve())
        h.update(name.encode())
        h.update(p.read_bytes())
    lines = ["source\tneutral"] + [f"photos/{link_name(ph.path)}\t" + ";".join(f"photos/{link_name(n)}" for n in ph.neutrals)
                                   for ph in photo_set.photos if ph.neutrals]
    map_path = folder / "own_neutrals.tsv"
    text = "\n".join(lines) + "\n"
    if not map_path.is_file() or map_path.read_text() != text:
        map_path.write_text(text)
    h.update(text.encode())
    return photos_dir, map_path, h.hexdigest()[:12]


def analysed_csv(photo_set: PhotoSet, mode: str, cache: Path, version: str | None = None,
                 flags: tuple[str, ...] = ()) -> Path:
    """The analyzer's CSV of the set in a neutral mode ("own" or "generic"), cached; ``flags``: more
    of the analyzer's options (a trial's measurement, e.g. ``--mirror``), cached apart."""
    from lab.evaluation.clips import run_analyzer_to_csv  # the one way the lab runs the analyzer

    if mode not in MODES:
        raise ValueError(f"neutral mode must be one of {MODES}")
    folder = cache / photo_set.name
    photos_dir, map_path, data_hash = stage_photos(photo_set, folder)
    kind = mode + "".join(f"+{f.lstrip('-')}" for f in flags)  # "own", "own+mirror", ...
    path = folder / f"{kind}-{data_hash}-{version or fap_code_version()}.csv"
    if not path.is_file():
        neutral = ["--neutral-map", str(map_path)] if mode == "own" else ["--neutral", "generic"]
        run_analyzer_to_csv([str(photos_dir), "--stills", "--no-model", "--blendshapes", *neutral, *flags], path,
                            f"{photo_set.name} ({mode} neutral)", TIMEOUT_S)
        for stale in folder.glob(f"{kind}-*.csv"):
            if stale != path:
                stale.unlink(missing_ok=True)
    return path


@dataclass
class LabelledTable:
    """A set's FAP table in one neutral mode.  ``table.soft``: the observers' shares where the set
    has them (tcce), else the label's one-hot; a calm photo's row is zero (Theta unknown)."""

    set_name: str
    mode: str
    table: FapTable  # labels: expression or "neutral"; performers: the subject


def load_set(name: str, mode: str, cache: Path, root: Path, flags: tuple[str, ...] = ()) -> LabelledTable:
    """The set's photos that have a face (and, in "own" mode, a calm photo of the same person);
    ``flags``: as `analysed_csv`'s."""
    photo_set = PHOTO_SETS[name](root)
    info = photo_set.by_name()
    table = read_fap_csv([analysed_csv(photo_set, mode, cache, flags=flags)],
                         labels={n: (p.label, p.subject) for n, p in info.items()})
    keep = np.array([Path(s).name in info and (mode == "generic" or bool(info[Path(s).name].neutrals))
                     for s in table.sources])
    table = table.subset(keep)
    soft = np.zeros((len(table), len(EXPRESSIONS)))
    for i, s in enumerate(table.sources):
        p = info[Path(s).name]
        if p.soft is not None and sum(p.soft) > 0:
            soft[i] = np.array(p.soft) / sum(p.soft)
        elif p.label in EXPRESSIONS:
            soft[i, EXPRESSIONS.index(p.label)] = 1.0
    table.soft = soft
    return LabelledTable(name, mode, table)


def cached_loader(cache: str | Path, prog: str, transform=None, flags: tuple[str, ...] = ()):
    """``load(name, mode)``: `load_set` of ../shared/data (measured with the analyzer's ``flags``), each
    (set, mode) read once and passed through ``transform(LabelledTable) -> LabelledTable`` if given;
    None, after one line on stderr naming `prog`, when ../shared/data is absent.  The lab commands'
    one way to read the photo sets."""
    from functools import lru_cache

    from lab.shared_data import shared_data_or_say

    root = shared_data_or_say(prog)
    if root is None:
        return None

    def read(name: str, mode: str) -> LabelledTable:
        table = load_set(name, mode, Path(cache), root, flags)
        return transform(table) if transform is not None else table
    return lru_cache(maxsize=None)(read)
