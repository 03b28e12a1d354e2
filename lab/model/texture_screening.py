"""Screening: does the skin's texture (wrinkles, furrows) carry what the landmarks miss?

    python -m lab.model.texture_screening [--eye-distance 64] [--cache out/model_cache]

FACS codes some AUs by the furrows they make as much as by what moves: AU9's wrinkles across the
nasal root and the nose's sides, AU4's vertical furrows between the brows, AU1+2's across the
forehead, AU6's crow's feet, AU17's chin boss.  Landmarks see none of it, and the model's residual
errors are anger read as disgust (AU4 vs AU9) and sadness vs disgust.  So each photo is aligned on
its eye corners (similarity transform, eye distance ``--eye-distance`` px) and the mean gradient
magnitude in landmark-anchored boxes is taken relative to the whole face's; a photo's feature is its
log ratio minus that of the person's own calm photo(s), so that skin, lighting and the camera's
sharpness cancel.  The regression (`lab.model.baseline`'s, C = 0.1) on the committed FAP columns and
the extra measures, with and without each box, leave-one-subject-out within tcce_dev and CK+ and
across sets, says whether a texture node would be worth the model's structure.  Figures:
lab/model/README.md ("Tried and not adopted").
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

from lab.model.baseline import loso_accuracy, predicted
from lab.model.datasets import PHOTO_SETS, load_set

# (name, anchor landmarks (the box's centre is their mean plus the offset), offset and half-size in eye
# distances (x, y; x to the image's right once aligned), gradient: x | y | magnitude)
REGIONS = (
    ("glabella, vertical furrows", (9, 168), (0, 0), (0.22, 0.22), "x"),
    ("glabella", (9, 168), (0, 0), (0.22, 0.22), "m"),
    ("nasal root, across", (168, 6), (0, 0), (0.18, 0.15), "y"),
    ("nasal root", (168, 6), (0, 0), (0.18, 0.15), "m"),
    ("nose sides", (6, 197), (0, 0), (0.35, 0.15), "m"),
    ("forehead, across", (151,), (0, 0), (0.55, 0.2), "y"),
    ("crow's feet, right", (33,), (-0.2, 0), (0.12, 0.18), "m"),
    ("crow's feet, left", (263,), (0.2, 0), (0.12, 0.18), "m"),
    ("lower lid, right", (145,), (0, 0.15), (0.2, 0.1), "m"),
    ("lower lid, left", (374,), (0, 0.15), (0.2, 0.1), "m"),
    ("nasolabial, right", (129, 61), (0, 0), (0.15, 0.2), "m"),
    ("nasolabial, left", (358, 291), (0, 0), (0.15, 0.2), "m"),
    ("chin", (17, 152), (0, 0), (0.3, 0.15), "m"),
)
FACE = ((234, 454), (0, 0), (0.9, 0.9))  # the whole face: what each box is taken relative to
SETS = ("tcce", "ckplus", "yale")


def aligned(gray: np.ndarray, pixels: np.ndarray, eye_distance: float) -> tuple[np.ndarray, np.ndarray]:
    """The image turned and scaled so that the eye centres lie level, ``eye_distance`` px apart, and
    the landmarks in it (x, y)."""
    right, left = (pixels[33, :2] + pixels[133, :2]) / 2, (pixels[362, :2] + pixels[263, :2]) / 2
    v = left - right
    scale, angle = eye_distance / np.linalg.norm(v), np.arctan2(v[1], v[0])
    c, s = scale * np.cos(-angle), scale * np.sin(-angle)
    m = np.array([[c, -s, 0.0], [s, c, 0.0]])
    size = (int(4 * eye_distance), int(4.5 * eye_distance))
    m[:, 2] = np.array([size[0] / 2, size[1] * 0.38]) - m[:, :2] @ ((right + left) / 2)
    if scale < 1:  # shrinking: low-pass first, as area averaging would
        gray = cv2.GaussianBlur(gray, (0, 0), 0.5 / scale)
    out = cv2.warpAffine(gray, m, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return out.astype(np.float32), pixels[:, :2] @ m[:, :2].T + m[:, 2]


def texture(img: np.ndarray, points: np.ndarray, eye_distance: float) -> np.ndarray:
    """(len(REGIONS),) log mean gradient of each box minus the whole face's."""
    g = cv2.GaussianBlur(img, (0, 0), 1.0)
    gx, gy = np.abs(cv2.Sobel(g, cv2.CV_32F, 1, 0)), np.abs(cv2.Sobel(g, cv2.CV_32F, 0, 1))
    maps = {"x": gx, "y": gy, "m": np.hypot(gx, gy)}

    def mean_in(anchor, offset, half, kind) -> float:
        c = points[list(anchor)].mean(0) + np.array(offset) * eye_distance
        h = np.array(half) * eye_distance
        (x0, y0), (x1, y1) = np.maximum(c - h, 0).astype(int), (c + h).astype(int)
        patch = maps[kind][y0:y1, x0:x1]
        return float(patch.mean()) if patch.size > 4 else np.nan
    face = np.log(mean_in(*FACE, "m") + 1e-3)
    return np.array([np.log(mean_in(a, o, h, k) + 1e-3) - face for _, a, o, h, k in REGIONS])


def textures(root: Path, eye_distance: float) -> dict[Path, np.ndarray]:
    """Every photo's and every calm reference's `texture`, by path (photos without a face left out)."""
    from analyzer.tracker import FaceTracker

    tracker, out = FaceTracker(video=False), {}
    for name in SETS:
        photos = PHOTO_SETS[name](root).photos
        for path in sorted({p.path for p in photos} | {n for p in photos for n in p.neutrals}):
            bgr = cv2.imread(str(path))
            det = None if bgr is None else tracker.track(bgr)
            if det is not None:
                out[path] = texture(*aligned(cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), det.pixels, eye_distance),
                                    eye_distance)
    return out


def columns(name: str, root: Path, cache: Path, tex: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(committed columns, texture against the own calm photo, label index, person) of a set's
    expression photos measured against the person's calm photo."""
    table = load_set(name, "own", cache, root).table
    info = PHOTO_SETS[name](root).by_name()
    rows = []
    for source in table.sources:
        photo = info[Path(source).name]
        calm = [tex[n] for n in photo.neutrals if n in tex]
        rows.append(tex[photo.path] - np.mean(calm, 0) if photo.path in tex and calm else np.full(len(REGIONS), np.nan))
    y, keep = table.theta_index(), table.theta_index() >= 0
    people = np.array([f"{name}:{p}" for p in table.performers])
    return np.hstack([table.values, table.extra_columns()])[keep], np.array(rows)[keep], y[keep], people[keep]


def report(sets: dict, picks: list[tuple[str, list[int]]]) -> None:
    """One line per choice of texture columns: LOSO within tcce and CK+, and across sets."""
    def x(name, cols):
        base, tex, y, people = sets[name]
        return np.hstack([base, tex[:, cols]]), y, people
    print("texture columns | tcce LOSO | CK+ LOSO | tcce -> CK+ | CK+ -> tcce | tcce+CK+ -> yale")
    for label, cols in picks:
        (xt, yt, pt), (xc, yc, pc), (xy, yy, _) = x("tcce", cols), x("ckplus", cols), x("yale", cols)
        both = predicted(np.vstack([xt, xc]), np.concatenate([yt, yc]), xy)
        print(f"{label} | {loso_accuracy(xt, yt, pt):.3f} | {loso_accuracy(xc, yc, pc):.3f} | {np.mean(predicted(xt, yt, xc) == yc):.3f} | "
              f"{np.mean(predicted(xc, yc, xt) == yt):.3f} | {np.mean(both == yy):.3f}", flush=True)


def main(argv: list[str] | None = None) -> int:
    from lab.shared_data import shared_data_or_say

    parser = argparse.ArgumentParser(prog="python -m lab.model.texture_screening", description=__doc__.split("\n")[0])
    parser.add_argument("--eye-distance", type=float, default=64.0, help="px between the eye centres once aligned")
    parser.add_argument("--cache", default="out/model_cache", help="where the analyzer's CSVs of the sets are kept")
    args = parser.parse_args(argv)
    root = shared_data_or_say("texture_screening")
    if root is None:
        return 1
    tex = textures(root, args.eye_distance)
    sets = {n: columns(n, root, Path(args.cache), tex) for n in SETS}
    picks = [("none (the committed columns)", []), ("all", list(range(len(REGIONS))))]
    report(sets, picks + [(f"+ {r[0]}", [j]) for j, r in enumerate(REGIONS)])
    return 0


if __name__ == "__main__":
    sys.exit(main())
