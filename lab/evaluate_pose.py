"""How good is the paper's pose (Sec. IV-C) on real faces?  ``python -m lab.evaluate_pose``

Two references, mean absolute error per angle (degrees, `protocol.pose_convention`):

1. ``../shared/data/aflw2000_sample``: 16 in-the-wild stills with ground-truth pose
   (``Pose_Para`` = pitch, yaw, roll in radians, 3DDFA's convention).  Stills, so the
   shape model is the generic neutral face.  The 3DDFA angles are mapped to ours by
   sign only (all three flip; checked against the landmarker's own matrix on the
   sample), and the signs are printed with the table.  The landmarker's matrix against
   the same ground truth is printed as a yardstick.
2. ``../shared/data/video_dev``: the tracker's own facial transformation matrix on each
   clip, frame by frame (our default: shape calibrated on the first frames).

Rows are printed for all faces and for those within ±40° (the paper's stated range).
Exits 0 with a note when the data folder is absent.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import numpy as np

from protocol.canonical_face import load_canonical_face
from analyzer.pipeline import FrameMeasurer, analyze_frames
from analyzer.pose import POSE_POINT_SETS, control_set, estimate_pose, to_up_frame
from analyzer.sources import read_image
from analyzer.tracker import FaceTracker
from protocol.pose_convention import angles_from_rotation
from lab.shared_data import SHARED_DATA


# 3DDFA (pitch, yaw, roll) -> ours: all three flip (3DDFA: image y down, angles of the
# camera about the face); checked on the sample against the landmarker's own matrix
# against the landmarker's own matrix (see the table's "sign" line).
AFLW_SIGNS = {"yaw": -1.0, "pitch": -1.0, "roll": -1.0}


def _mae(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(a - b).mean(axis=0) if len(a) else np.full(3, np.nan)


def _row(name: str, ours: np.ndarray, ref: np.ndarray, mask: np.ndarray | None = None) -> str:
    if mask is not None:
        ours, ref = ours[mask], ref[mask]
    e = _mae(ours, ref)
    return f"{name:<40} {len(ours):>5} {e[0]:>8.2f} {e[1]:>8.2f} {e[2]:>8.2f}"


def evaluate_aflw(folder: Path) -> list[str]:
    import scipy.io

    generic = load_canonical_face().vertices
    sets = {name: control_set(name) for name in POSE_POINT_SETS}
    ours: dict[str, list] = {name: [] for name in sets}
    truth, tracker_ref = [], []
    with FaceTracker(video=False, blendshapes=False) as tracker:
        for mat in sorted((folder / "annotations_mat").glob("*.mat")):
            image = folder / "images" / (mat.stem + ".jpg")
            det = tracker.track(read_image(image))
            if det is None:
                logging.getLogger(__name__).info("%s: no face found", image.name)
                continue
            pitch, yaw, roll = np.degrees(scipy.io.loadmat(str(mat))["Pose_Para"][0, :3])
            truth.append((AFLW_SIGNS["yaw"] * yaw, AFLW_SIGNS["pitch"] * pitch, AFLW_SIGNS["roll"] * roll))
            for name, (idx, w) in sets.items():
                ours[name].append(estimate_pose(to_up_frame(det.pixels), generic, idx, w).angles)
            tracker_ref.append(angles_from_rotation(det.transform[:3, :3]))
    truth, tracker_ref = np.array(truth), np.array(tracker_ref)
    n_total = len(list((folder / "annotations_mat").glob("*.mat")))
    within = np.all(np.abs(truth) <= 40, axis=1)
    lines = [f"AFLW2000-3D sample: {len(truth)} of {n_total} faces found; generic shape model; "
             f"3DDFA signs yaw {AFLW_SIGNS['yaw']:+.0f}, pitch {AFLW_SIGNS['pitch']:+.0f}, roll {AFLW_SIGNS['roll']:+.0f}"]
    for name in sets:
        o = np.array(ours[name])
        lines.append(_row(f"ours [{name}] vs truth (all)", o, truth))
        lines.append(_row(f"ours [{name}] vs truth (<=40)", o, truth, within))
    lines.append(_row("landmarker matrix vs truth (all)", tracker_ref, truth))
    lines.append(_row("landmarker matrix vs truth (<=40)", tracker_ref, truth, within))
    return lines


def evaluate_videos(folder: Path, max_frames: int | None, pose_points: str) -> list[str]:
    lines = [f"video_dev: ours [{pose_points}] (shape calibrated on the first 5 faces) vs the landmarker's matrix"]
    all_ours, all_ref = [], []
    control, weights = control_set(pose_points)
    for clip in sorted(folder.glob("*.mp4")):
        ours, ref = [], []
        measurer = FrameMeasurer(control=control, weights=weights)
        for r in analyze_frames(str(clip), neutral=None, max_frames=max_frames, transform=True, measurer=measurer):
            if r.success and r.detection.transform is not None:
                ours.append(r.pose_angles)
                ref.append(angles_from_rotation(r.detection.transform[:3, :3]))
        ours, ref = np.array(ours).reshape(-1, 3), np.array(ref).reshape(-1, 3)
        span = np.ptp(ref, axis=0) if len(ref) else np.zeros(3)
        lines.append(_row(f"{clip.stem} (ref range {span[0]:.0f}/{span[1]:.0f}/{span[2]:.0f})", ours, ref))
        all_ours.append(ours)
        all_ref.append(ref)
    if all_ours:
        o, r = np.concatenate(all_ours), np.concatenate(all_ref)
        lines.append(_row("all clips", o, r))
        lines.append(_row("all clips, |ref|<=40", o, r, np.all(np.abs(r) <= 40, axis=1)))
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m lab.evaluate_pose", description=__doc__.splitlines()[0])
    p.add_argument("--data", type=Path, default=SHARED_DATA, help="shared data folder (default ../shared/data)")
    p.add_argument("--max-frames", type=int, default=None, help="per video clip")
    p.add_argument("--pose-points", nargs="+", choices=POSE_POINT_SETS, default=list(POSE_POINT_SETS),
                   help="control-point sets to evaluate on the videos (default: both)")
    args = p.parse_args(argv)
    logging.basicConfig(level="WARNING")
    header = f"{'comparison':<40} {'n':>5} {'yaw':>8} {'pitch':>8} {'roll':>8}   (mean absolute error, degrees)"
    print(header)
    done = False
    if (args.data / "aflw2000_sample" / "annotations_mat").is_dir():
        print("\n".join(evaluate_aflw(args.data / "aflw2000_sample")))
        done = True
    else:
        print(f"skipped: {args.data / 'aflw2000_sample'} not present")
    if (args.data / "video_dev").is_dir():
        for name in args.pose_points:
            print("\n".join(evaluate_videos(args.data / "video_dev", args.max_frames, name)))
        done = True
    else:
        print(f"skipped: {args.data / 'video_dev'} not present")
    if not done:
        print("nothing to evaluate (no shared data); exit 0")
    return 0


if __name__ == "__main__":
    sys.exit(main())
