"""Screening of candidate measures with the regression, before any change to the model's structure.

    python -m lab.model.screening dump [--out out/screening]       # landmarks of every photo, once
    python -m lab.model.screening measures [--mode own|generic]     # one more landmark distance each
    python -m lab.model.screening resting-offsets                   # a person's resting shape from the photo
    python -m lab.model.screening padding                           # faces found with the retry inside a border
    python -m lab.model.screening blendshapes                       # the landmarker's blendshapes beside the FAPs

``dump`` runs the shipped analyzer's stages in-process on the photo sets (`lab.model.datasets`) and
keeps each photo's pose-free points and its neutral's (`analyzer.pose.face_frame_points`), so a new
distance is a few array operations away (and its blendshape scores).  ``measures`` adds one candidate distance at a time (and all
together) to the committed measures and prints the regression's leave-one-subject-out accuracy within
tcce_dev and CK+; ``resting-offsets`` predicts each person's generic-measured calm FAPs from landmarks
expression barely moves (ridge regression on other people's calm photos) and subtracts them.  Why: a
regression on the same rows is the cheap upper reference of what a measure carries; only what helps
it is worth a model node.  Figures: lab/model/README.md ("Tried and not adopted").
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from lab.model.baseline import loso_accuracy, predicted
from protocol.facs import EXTRA_MEASURES, MEASURED_KEYS, MEASURES
from protocol.feature_points import landmark
from protocol.vocabulary import AXIS_INDEX, EXPRESSIONS

# (moving point, reference, axis, sign, FAPU) of each candidate: the measures the build now reads beside
# the committed ones (`protocol.facs.EXTRA_MEASURES`, screened here first)
CANDIDATES = {k: (m.point, m.reference, m.axis, m.sign, m.fapu) for k, m in EXTRA_MEASURES.items()}
# landmarks (MediaPipe indices) expression barely moves: the upper face outline, the nose, the eye corners
RIGID = [10, 338, 297, 332, 284, 251, 389, 356, 454, 323, 93, 234, 127, 162, 21, 54, 103, 67, 109,
         1, 2, 4, 5, 6, 168, 195, 197, 98, 327, 129, 358, 48, 278, 33, 133, 263, 362]
SETS = ("tcce", "ckplus", "yale")


def dump(root: Path, cache: Path, out: Path, mode: str) -> None:
    from analyzer.pipeline import FrameMeasurer, analyze_stills
    from analyzer.pose import face_frame_points
    from lab.model.datasets import PHOTO_SETS, stage_photos

    class Keeping(FrameMeasurer):
        rows: list = []

        def measure(self, frame, det, neutral, track_ms):
            if det is not None and neutral is not None:
                pose, pts = face_frame_points(det.pixels, neutral.shape_model, self.control, self.weights)
                self.rows.append((frame.name, pts.copy(), neutral.points.copy(), dict(neutral.fapus), det.blendshapes))
            return super().measure(frame, det, neutral, track_ms)

    out.mkdir(parents=True, exist_ok=True)
    for name in SETS:
        photo_set = PHOTO_SETS[name](root)
        photos_dir, map_path, _ = stage_photos(photo_set, cache / name)
        m = Keeping(None)
        m.rows = []
        kw = {"neutral_map": str(map_path)} if mode == "own" else {"neutral": "generic"}
        for _ in analyze_stills(str(photos_dir), measurer=m, blendshapes=True, **kw):
            pass
        by = photo_set.by_name()
        # own mode: only photos with a calm photo of the person (`lab.model.datasets.load_set`)
        keep = [r for r in m.rows if r[0] in by and (mode == "generic" or by[r[0]].neutrals)]
        keys = sorted(keep[0][3])
        np.savez_compressed(out / f"{name}-{mode}.npz", labels=np.array([by[r[0]].label for r in keep]),
                            subjects=np.array([f"{name}:{by[r[0]].subject}" for r in keep]),
                            points=np.stack([r[1] for r in keep]), neutral=np.stack([r[2] for r in keep]),
                            fapus=np.array([[r[3][k] for k in keys] for r in keep]), fapu_keys=np.array(keys),
                            blendshapes=np.stack([r[4] for r in keep]))
        print(f"{name} ({mode}): {len(keep)} photos", flush=True)


def distance(z, point: str, ref: str, axis: str, sign: int, fapu: str) -> np.ndarray:
    """(n,) the measure against each photo's neutral, FAPU (`analyzer.faps` semantics)."""
    i, j, a = landmark(point), landmark(ref), AXIS_INDEX[axis]
    d = (z["points"][:, i, a] - z["points"][:, j, a]) - (z["neutral"][:, i, a] - z["neutral"][:, j, a])
    return sign * d / z["fapus"][:, list(z["fapu_keys"]).index(fapu)]


def committed(z) -> np.ndarray:
    keys = [k for k in MEASURED_KEYS if not k.endswith("_")]  # an opposite variant is the same number
    m = [MEASURES[k] for k in keys]
    return np.nan_to_num(np.stack([distance(z, x.point, x.reference, x.axis, x.sign, x.fapu) for x in m], axis=1))


def _expressions(z):
    e = np.isin(z["labels"], EXPRESSIONS)
    y = np.array([EXPRESSIONS.index(lb) if lb in EXPRESSIONS else -1 for lb in z["labels"]])
    return e, y


def measures(folder: Path, mode: str) -> None:
    for name in ("tcce", "ckplus"):
        z = dict(np.load(folder / f"{name}-{mode}.npz"))
        e, y = _expressions(z)
        base, s = committed(z)[e], z["subjects"][e]
        extra = {k: np.nan_to_num(distance(z, *v))[e][:, None] for k, v in CANDIDATES.items()}
        print(f"{name} ({mode}, {e.sum()} photos): committed measures {loso_accuracy(base, y[e], s):.3f}; "
              f"all candidates {loso_accuracy(np.hstack([base, *extra.values()]), y[e], s):.3f}", flush=True)
        for k, col in extra.items():
            print(f"  + {k:<18} {loso_accuracy(np.hstack([base, col]), y[e], s):.3f}", flush=True)


def blendshapes(folder: Path) -> None:
    """The regression on the committed measures, then with the blendshapes `lab.model.own_estimate`
    reads, then with all 52: leave-one-subject-out within each set and across sets."""
    from lab.model.data import blendshape_columns
    from lab.model.own_estimate import BLENDSHAPES

    columns = {"measures": lambda z: committed(z),
               "+ the model's 30": lambda z: np.hstack([committed(z), blendshape_columns(z["blendshapes"], BLENDSHAPES)]),
               "+ all 52": lambda z: np.hstack([committed(z), z["blendshapes"]])}
    for mode in ("generic", "own"):
        zs = {name: dict(np.load(folder / f"{name}-{mode}.npz")) for name in SETS}
        for what, cols in columns.items():
            scores = []
            for name, z in zs.items():
                e, y = _expressions(z)
                scores.append(f"{name} {loso_accuracy(cols(z)[e], y[e], z['subjects'][e]):.3f}")
            for a, b in (("tcce", "ckplus"), ("ckplus", "tcce")):
                (ea, ya), (eb, yb) = _expressions(zs[a]), _expressions(zs[b])
                scores.append(f"{a}->{b} {np.mean(predicted(cols(zs[a])[ea], ya[ea], cols(zs[b])[eb]) == yb[eb]):.3f}")
            print(f"{mode} neutral, {what:<16} LOSO " + ", ".join(scores), flush=True)


def _ridge(a: np.ndarray, b: np.ndarray, lam: float):
    from lab.model.own_estimate import ridge

    mean, scale, w, bias = ridge(a, b, lam)
    return lambda q: ((q - mean) / scale) @ w + bias


def resting_offsets(folder: Path, strengths: tuple[float, ...] = (10.0, 100.0, 1000.0)) -> None:
    zs = [dict(np.load(folder / f"{name}-generic.npz")) for name in SETS]
    x = np.concatenate([committed(z) for z in zs])
    ens = [z["fapus"][:, list(z["fapu_keys"]).index("ENS")] for z in zs]
    r = np.concatenate([((z["points"][:, RIGID] - z["neutral"][:, RIGID]) / e[:, None, None]).reshape(len(e), -1)
                        for z, e in zip(zs, ens)])
    labels, people = np.concatenate([z["labels"] for z in zs]), np.concatenate([z["subjects"] for z in zs])
    set_of = np.concatenate([[n] * len(z["labels"]) for n, z in zip(SETS, zs)])
    calm = labels == "neutral"
    for lam in strengths:
        corrected, err, err0 = np.empty_like(x), [], []
        for p in np.unique(people):
            te = people == p
            f = _ridge(r[~te & calm], x[~te & calm], lam)
            corrected[te] = x[te] - f(r[te])
            if (te & calm).any():
                err.append(np.abs(x[te & calm] - f(r[te & calm])).mean())
                err0.append(np.abs(x[te & calm] - x[~te & calm].mean(0)).mean())
        print(f"ridge strength {lam:g}: calm photos' offsets, mean abs error {np.mean(err):.1f} FAPU "
              f"(population mean: {np.mean(err0):.1f})")
        e = np.isin(labels, EXPRESSIONS)
        y = np.array([EXPRESSIONS.index(lb) if lb in EXPRESSIONS else -1 for lb in labels])
        for name in ("tcce", "ckplus"):
            sel = e & (set_of == name)
            print(f"  {name}, generic neutral, LOSO: as measured {loso_accuracy(x[sel], y[sel], people[sel]):.3f}, "
                  f"offsets removed {loso_accuracy(corrected[sel], y[sel], people[sel]):.3f}", flush=True)


# The photo folders `padding` reads: every set's pictures, and the two sets only ever scored.
PADDING_FOLDERS = ("tcce_dev", "ckplus_dev", "yalefaces", "wild_stills", "aflw2000_sample")


def padding(root: Path) -> None:
    """Faces found in each photo folder as they are and with the analyzer's retry inside a border
    (`analyzer.tight_crops`, the issue's "pad tight crops"), and how far the landmarks of a photo
    found as it is move when it is read inside the border instead."""
    import cv2

    from analyzer.sources import IMAGE_EXTENSIONS
    from analyzer.tight_crops import with_border, without_border
    from analyzer.tracker import FaceTracker, TrackerInput

    with FaceTracker(video=False, blendshapes=False, transform=False) as tracker:
        def once(bgr):  # the landmarker's one reading, without the retry
            return tracker.landmark(TrackerInput(tracker.prepare(bgr).image, (0, 0)))

        for name in PADDING_FOLDERS:
            files = sorted(p for p in (root / name).rglob("*") if p.suffix.lower() in IMAGE_EXTENSIONS)
            images = [img for img in map(lambda f: cv2.imread(str(f)), files) if img is not None]
            found, retried, shifts = 0, 0, []
            for img in images:
                plain = once(img)
                bordered, border = with_border(img)
                padded = once(bordered)
                padded = None if padded is None else without_border(padded, (img.shape[1], img.shape[0]), border)
                found += plain is not None
                retried += plain is None and padded is not None
                if plain is not None and padded is not None:
                    xy = lambda o: o.normalized[:, :2] * img.shape[1::-1]  # noqa: E731
                    eyes = np.linalg.norm(xy(plain)[33] - xy(plain)[263])
                    shifts.append(np.median(np.linalg.norm(xy(plain) - xy(padded), axis=1)) / eyes)
            moved = (f"the landmarks of a face found both ways move {np.median(shifts):.2%} of the eye distance "
                     f"(median; 90th percentile {np.percentile(shifts, 90):.2%})" if shifts else "")
            print(f"{name}: {len(images)} photos, faces found {found} as they are, {found + retried} with the "
                  f"retry inside a border; {moved}", flush=True)


def main(argv: list[str] | None = None) -> int:
    from lab.shared_data import ABSENT, shared_data_root

    ap = argparse.ArgumentParser(prog="python -m lab.model.screening", description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=("dump", "measures", "resting-offsets", "padding", "blendshapes"))
    ap.add_argument("--mode", choices=("own", "generic"), default="own", help="measures: the neutral")
    ap.add_argument("--out", default="out/screening", help="where dump keeps the landmarks")
    ap.add_argument("--cache", default="out/model_cache")
    args = ap.parse_args(argv)
    folder = Path(args.out)
    root = shared_data_root()
    if args.what in ("dump", "padding") and root is None:
        print(f"screening: {ABSENT}", file=sys.stderr)
        return 2
    if args.what == "padding":
        padding(root)
        return 0
    if args.what == "dump":
        for mode in ("own", "generic"):
            dump(root, Path(args.cache), folder, mode)
        return 0
    if not (folder / "tcce-own.npz").is_file():
        print(f"screening: no landmarks in {folder}; run `python -m lab.model.screening dump` first", file=sys.stderr)
        return 2
    if args.what == "measures":
        measures(folder, args.mode)
    elif args.what == "blendshapes":
        blendshapes(folder)
    else:
        resting_offsets(folder)
    return 0


if __name__ == "__main__":
    sys.exit(main())
