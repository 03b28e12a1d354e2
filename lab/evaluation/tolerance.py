"""Section VII-C, Fig. 24: tolerance of the reconstructed animation to FAP measurement errors.

On a smiling clip the measured FAPs are corrupted on purpose (the paper's two: FAP 4 of
frame 13 set to 0, FAP 4 of frame 15 raised by half its value; plus a few of our own on
the mouth corners).  Two faces are driven from them:

* direct: the corrupted FAP values go straight to the deformation (what a decoder of a
  direct MPEG-4 FAP stream would show);
* this system: the corrupted FAPs go through the analysis DBN, the 9-byte frame and the
  synthesis BN, and the reconstructed FAPs drive the same deformation.

We report the largest frame-to-frame move of the mouth vertices (8.3/8.4 corners, 8.1
upper lip middle) and the largest difference from the same approach fed clean FAPs.
"""

from __future__ import annotations

import logging

import numpy as np

from lab.evaluation import plots
from lab.evaluation.context import Context, Unavailable
from lab.evaluation.fap_sequence import CODED_FAPS, faps_from_measures, measures_from_faps
from lab.evaluation.report import Section
from lab.evaluation.system import filter_probabilities, nine_byte_round_trip
from protocol.vocabulary import EXPRESSIONS

log = logging.getLogger(__name__)

# (frame, FAP, action, factor): set = value * factor, add = value + factor * value
CORRUPTIONS: tuple[tuple[int, int, str, float], ...] = (
    (13, 4, "set", 0.0),  # the paper's: FAP 4 of frame 13 -> 0
    (15, 4, "add", 0.5),  # the paper's: FAP 4 of frame 15 + half its value
    (18, 59, "set", 0.0),  # left mouth corner raise missed
    (21, 53, "add", 0.5),  # left mouth corner stretch over-measured
    (24, 3, "add", 1.0),  # jaw opening doubled
)
WATCHED_POINTS = ("8.3", "8.4", "8.1")


def corrupt(sequence: np.ndarray, corruptions=CORRUPTIONS, start: int = 0) -> tuple[np.ndarray, list[int]]:
    """A copy of a (frames, len(CODED_FAPS)) sequence with the corruptions applied, their frame
    numbers counted from `start` (frames past the end are skipped); returns it and the clip
    frames actually touched."""
    out = sequence.copy()
    touched = []
    for frame, fap, action, factor in corruptions:
        frame += start
        if frame >= len(out) or fap not in CODED_FAPS:
            continue
        j = CODED_FAPS.index(fap)
        v = out[frame, j]
        if not np.isfinite(v):
            continue
        out[frame, j] = v * factor if action == "set" else v + factor * v
        touched.append(frame)
    return out, sorted(set(touched))


def _rig():
    try:
        from synthesizer.deformation import FaceRig
        from synthesizer.face_model import default_face_model
    except ImportError as exc:
        raise Unavailable(f"synthesizer deformation not importable ({exc})") from None
    model = default_face_model()
    return model, FaceRig(model)


def direct_fap_values(sequence: np.ndarray) -> list[dict[int, float]]:
    """Per frame {FAP: value} as a direct FAP decoder would apply them (missing -> 0: no motion)."""
    return [{fap: (float(v) if np.isfinite(v) else 0.0) for fap, v in zip(CODED_FAPS, row)} for row in sequence]


def system_fap_values(sequence: np.ndarray, pose_deg: np.ndarray, model) -> tuple[list[dict[int, float]], np.ndarray]:
    from protocol.model import FapSynthesizer

    p = filter_probabilities([measures_from_faps(r) for r in sequence], model)
    received, _ = nine_byte_round_trip(p, pose_deg)
    synth = FapSynthesizer(model)
    return [synth.fap_values(q) for q in received], p


def point_tracks(rig, face, fap_frames: list[dict[int, float]]) -> tuple[np.ndarray, list[np.ndarray]]:
    """(frames, len(WATCHED_POINTS), 3) positions of the watched vertices, and all vertices per frame."""
    idx = [face.feature_vertices[p] for p in WATCHED_POINTS]
    all_v = [rig.deform(f) for f in fap_frames]
    return np.array([v[idx] for v in all_v]), all_v


def _jumps(track: np.ndarray) -> np.ndarray:
    """(frames-1, points) distance each point moved since the previous frame."""
    return np.linalg.norm(np.diff(track, axis=0), axis=2)


def _render_rows(face, rows_vertices: dict[str, list[np.ndarray]], frames: list[int]):
    """Mouth crops of the rendered face for the given frames, or None when GL is unavailable."""
    try:
        from synthesizer.renderer import NormalEstimator, Renderer
    except ImportError as exc:
        log.warning("renderer not importable: %s", exc)
        return None
    try:
        renderer = Renderer(face.faces, face.colors, face.n_vertices, width=480, height=480,
                            eye=(0.0, -3.5, 30.0), target=(0.0, -3.5, 1.0), fov_y_deg=20.0)
    except Exception as exc:  # no EGL here: the numbers still stand, the pictures are skipped
        log.warning("renderer unavailable: %s", exc)
        return None
    try:
        normals = NormalEstimator(face.faces, face.n_vertices)
        out = {}
        for name, verts in rows_vertices.items():
            out[name] = [(f"frame {f}", renderer.render(verts[f].astype(np.float32),
                                                        normals(verts[f]).astype(np.float32))) for f in frames]
        return out
    finally:
        renderer.release()


def tolerance(ctx: Context) -> Section:
    s = Section("4. Tolerance to FAP measurement errors (Fig. 24)")
    clip = ctx.smile_clip()
    model = ctx.model()
    face, rig = _rig()
    clean = faps_from_measures(clip.measures)
    # The paper's sequence (23 frames) runs neutral -> apex, its frames 13 and 15 on the way up.
    # Our clips start neutral for a variable time, so its frame 0 is put 10 frames before the
    # smile is half-way (on the clean run), which puts its frames 13/15 on the rise here too.
    p_clean = ctx.analysis_probabilities(clip)[:, EXPRESSIONS.index("happiness")]
    half = int(np.argmax(p_clean >= p_clean.min() + 0.5 * (p_clean.max() - p_clean.min())))
    start = max(0, half - 10)
    bad, touched = corrupt(clean, start=start)
    if not touched:
        raise Unavailable(f"clip {clip.name} has no measured values at the frames to corrupt")
    runs = {
        "direct FAPs": (direct_fap_values(clean), direct_fap_values(bad)),
        "this system": (system_fap_values(clean, clip.pose_deg, model)[0],
                        system_fap_values(bad, clip.pose_deg, model)[0]),
    }
    mw = float(np.linalg.norm(face.point("8.3") - face.point("8.4")))
    rows, traces, vertices = _mouth_motion(face, rig, runs, mw)
    _describe(s, clip.name, start, half, touched, mw, rows)
    s.table(["approach", "corner jump, clean FAPs (cm)", "corner jump, corrupted (cm)",
             "corner deviation (cm)", "corner deviation (% mouth width)", "8.1 jump, corrupted (cm)",
             "8.1 deviation (cm)"], rows)
    s.figure("Largest frame-to-frame move of the mouth corners (8.3/8.4) per frame; dotted lines = corrupted frames.",
             plots.jump_traces(ctx.figures / "fig24_corner_jumps.png", traces, touched,
                               f"Fig. 24: mouth-corner motion under FAP errors, clip {clip.name}"))
    _rendered_frames(s, ctx, clip, face, vertices, start, touched)
    return s


def _mouth_motion(face, rig, runs: dict, mw: float) -> tuple[list, dict, dict]:
    """Per approach: its table row, its corner-jump traces (clean, corrupted), its corrupted vertices."""
    rows, traces, vertices = [], {}, {}
    for name, (f_clean, f_bad) in runs.items():
        t_clean, _ = point_tracks(rig, face, f_clean)
        t_bad, v_bad = point_tracks(rig, face, f_bad)
        vertices[name] = v_bad
        j_clean, j_bad = _jumps(t_clean), _jumps(t_bad)
        dev = np.linalg.norm(t_bad - t_clean, axis=2)
        corners = [0, 1]
        traces[f"{name}, corrupted FAPs"] = j_bad[:, corners].max(axis=1)
        traces[f"{name}, clean FAPs"] = j_clean[:, corners].max(axis=1)
        rows.append([name, float(j_clean[:, corners].max()), float(j_bad[:, corners].max()),
                     float(dev[:, corners].max()), float(100 * dev[:, corners].max() / mw),
                     float(j_bad[:, 2].max()), float(dev[:, 2].max())])
    return rows, traces, vertices


def _describe(s: Section, clip_name: str, start: int, half: int, touched, mw: float, rows: list) -> None:
    desc = "; ".join(f"frame {f}: FAP {n} " + ("set to 0" if a == "set" and k == 0 else
                                              (f"× {k:g}" if a == "set" else f"+ {k:g} × its value"))
                     for f, n, a, k in CORRUPTIONS)
    s.text(f"Clip {clip_name} (smile).  Sequence frame 0 = clip frame {start} (10 frames before P(happiness) is "
           f"half-way, at clip frame {half}), so the paper's frames 13 and 15 fall on the rising smile; "
           f"corrupted clip frames {touched}.  Corruptions (sequence frames): {desc}.  Distances in the face "
           f"model's centimetres (its mouth width 8.3–8.4 is {mw:.2f} cm).  'jump' = largest frame-to-frame move "
           "of the vertex over the clip; 'deviation' = largest distance from the same approach driven by the "
           "clean FAPs (what the corruption did).")
    d_dev, o_dev = rows[0][3], rows[1][3]
    s.text(f"The corruptions moved the directly driven mouth corners by up to {d_dev:.2f} cm "
           f"({rows[0][4]:.0f}% of the mouth width); through this system by up to {o_dev:.2f} cm "
           f"({rows[1][4]:.1f}%).  Note the other side too: this system's own corner motion on clean FAPs "
           f"(largest jump {rows[1][1]:.2f} cm vs {rows[0][1]:.2f} cm direct) is as fast as the DBN's probability "
           "changes, which can be abrupt where it saturates.")


def _rendered_frames(s: Section, ctx: Context, clip, face, vertices: dict, start: int, touched) -> None:
    frames = [start + f for f in (12, 13, 14, 15, 16, 18, 21, 24) if start + f < clip.n_frames] or list(range(min(6, clip.n_frames)))
    pics = _render_rows(face, {"this system": vertices["this system"], "direct FAPs": vertices["direct FAPs"]},
                        frames)
    if pics is None:
        s.unavailable("rendered frames: no GL context (EGL) on this machine; the numbers above do not need one")
    else:
        crops = {name: [(label, img[110:470, 40:440]) for label, img in imgs] for name, imgs in pics.items()}
        s.figure("Fig. 24: rendered frames around the corrupted ones (top: this system; bottom: the face driven "
                 "directly by the corrupted FAPs).",
                 plots.image_rows(ctx.figures / "fig24_frames.png", crops,
                                  f"Fig. 24: corrupted frames {touched}, clip {clip.name}"))
