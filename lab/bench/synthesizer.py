"""``python -m lab.bench.synthesizer``: the synthesizer's speed on this machine (prints figures).

* one session at 640x480: rendered-and-read-back frames per second (target >= 100), per
  anti-aliasing mode;
* ``replay`` of a long recording at 640x480, encoding included, against render + readback
  alone measured in the same run (target >= 0.9 x; bar >= 100 fps);
* the live server (`synthesizer_live`): PSS of its process tree with 8 live 320x240 sessions
  (target <= 600 MB) and per extra session (<= 30 MB), 16 at 160x120 keeping up, and a paced
  session's largest gap between rendered frames while 15 sessions start (<= 60 ms);
* BN + deformation per frame (target <= 1 ms), with the head rotation and normals apart.

Timings are wall-clock medians of a few repeats; other work on the machine shows up in them.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import numpy as np

from protocol.stats_json import write_stats_json
from synthesizer.pipeline import FaceAnimator, FrameRenderer


def _inputs(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    p = rng.dirichlet(np.ones(6) * 0.5, size=n)
    pose = rng.uniform(-30, 30, size=(n, 3))
    return p, pose


def bench_cpu(animator: FaceAnimator, n: int = 2000) -> dict:
    p, pose = _inputs(n)
    t = {"bn": [], "deform": [], "rotate+normals": []}
    for i in range(n):
        t0 = time.perf_counter()
        faps = animator.fap_values(p[i])
        t1 = time.perf_counter()
        frontal = animator.rig.deform(animator.interpret(faps))  # as `FaceAnimator.pose` reads them
        t2 = time.perf_counter()
        animator.pose(faps, *pose[i])
        t3 = time.perf_counter()
        t["bn"].append(t1 - t0)
        t["deform"].append(t2 - t1)
        t["rotate+normals"].append((t3 - t2) - (t2 - t1))  # pose() = deform + rotation + normals
    return {k: 1000 * statistics.median(v) for k, v in t.items()}


def bench_single(animator: FaceAnimator, width: int, height: int, antialias: str,
                 seconds: float, in_flight: bool = True) -> tuple[float, float]:
    """(frames per second, process CPU ms per frame) for one renderer flat out, no outputs: each frame
    posed while the one before it is drawn, as `RenderEngine.submit` does (``in_flight=False``: one
    frame at a time, posed, drawn and read back before the next).

    CPU time per frame (all threads, llvmpipe's included) is the figure that other load on the
    machine disturbs least: with 2 idle cores a frame can take about half of it in wall time.
    """
    from protocol.frame import decode_frame, encode_frame

    r = FrameRenderer(width, height, antialias=antialias, animator=animator)
    try:
        p, pose = _inputs(64)
        frames = [decode_frame(encode_frame(p[i], *pose[i])) for i in range(64)]
        r.render_frame(frames[0])  # warm-up: shader compile, first allocation
        rates, cpu = [], []
        for _ in range(3):
            n, t0, c0 = 0, time.perf_counter(), time.process_time()
            posed = r.pose_frame(frames[0])
            r.draw(posed)
            while time.perf_counter() - t0 < seconds / 3:
                if in_flight:
                    posed_next = r.pose_frame(frames[(n + 1) % 64])
                    r.finish(posed)
                else:
                    r.finish(posed)
                    posed_next = r.pose_frame(frames[(n + 1) % 64])
                r.draw(posed_next)
                posed, n = posed_next, n + 1
            r.finish(posed)
            rates.append(n / (time.perf_counter() - t0))
            cpu.append(1000 * (time.process_time() - c0) / n)
        return statistics.median(rates), statistics.median(cpu)
    finally:
        r.close()


def bench_first_frame(animator: FaceAnimator, width: int = 160, height: int = 120) -> dict:
    """A new render engine's first frame (ms): drawn cold and after `RenderEngine.warm_up`, which every
    render worker does before it takes sessions; and the median of the five frames after it (the floor)."""
    from protocol.frame import decode_frame, encode_frame
    from synthesizer.engine import RenderEngine

    p, pose = _inputs(6)
    frames = [decode_frame(encode_frame(p[i], *pose[i])) for i in range(6)]
    out, later = {}, []
    for warm in (False, True):
        engine = RenderEngine(width, height, animator=animator)
        try:
            if warm:
                engine.warm_up()
            times = []
            for frame in frames:
                t0 = time.perf_counter()
                engine.renderer.render_frame(frame)
                times.append(1000 * (time.perf_counter() - t0))
        finally:
            engine.release()
        out["warm" if warm else "cold"] = times[0]
        later += times[1:]
    out["later"] = statistics.median(later)
    return out


def bench_replay(animator: FaceAnimator, frames: int, fingerprint: bytes, folder: Path) -> dict:
    """``replay`` of a ``frames``-long recording at 640x480 (default FXAA), encoding included."""
    from protocol.frame import encode_frame
    from protocol.header import SessionHeader
    from protocol.recording import RecordingWriter
    from synthesizer.replay import render_recording

    p, pose = _inputs(frames, seed=3)
    recording = folder / "bench.nb"
    with RecordingWriter(recording, SessionHeader(30.0, fingerprint, session_name="bench"), overwrite=True) as w:
        for i in range(frames):
            w.write_frame(encode_frame(p[i], *pose[i]))
    c0 = time.process_time()
    stats = render_recording(recording, folder / "bench.mp4", width=640, height=480, animator=animator)
    cpu_ms = 1000 * (time.process_time() - c0) / max(stats["frames"], 1)  # all threads, llvmpipe's and x264's
    return {"frames": stats["frames"], "fps": stats["fps"], "cpu_ms": cpu_ms, "stage_ms": stats["stage_ms"]}


def _load() -> str:
    try:
        return " ".join(open("/proc/loadavg").read().split()[:3])
    except OSError:
        return "?"


def _replay_figure(animator: FaceAnimator, fp: bytes, tmp: Path, args) -> dict:
    """Replay against its floor, render + readback alone measured just before."""
    floor, floor_cpu = bench_single(animator, 640, 480, "fxaa", args.seconds)
    replay = bench_replay(animator, args.replay_frames, fp, tmp)
    print(f"replay 640x480 fxaa, encoding included: {replay['fps']:.1f} fps vs render + readback alone "
          f"{floor:.1f} fps (floor, same run): {replay['fps'] / floor:.2f} x (target >= 0.9; bar >= 100 fps, "
          f"goal >= 150); CPU {replay['cpu_ms']:.1f} vs {floor_cpu:.1f} ms/frame [load {_load()}]")
    return {"replay_640x480": {**replay, "floor_fps": floor, "floor_cpu_ms": floor_cpu,
                               "ratio": replay["fps"] / floor, "load": _load()}}


def _live_figures(fp: bytes, tmp: Path, args) -> dict:
    """The live server's memory and keep-up, 8 (--sessions) at 320x240 and 16 at 160x120."""
    from lab.bench import synthesizer_live as live

    figures = {}
    for n, size in ((args.sessions, "320x240"), (16, "160x120")):
        m = live.bench_memory_and_keep_up(tmp / f"live{n}", fp, n, size, args.live_seconds)
        figures[f"live_{n}x{size}"] = {**m, "load": _load()}
        fps = m["rendered_fps_each"]
        print(f"{n} live sessions {size} paced at 30 fps: server tree PSS {m['pss_live_mb']:.0f} MB "
              f"(idle {m['pss_idle_mb']:.0f}; target <= 600 for 8 at 320x240), one more session "
              f"+{m['pss_per_extra_session_mb']:.1f} MB (target <= 30); each rendered {min(fps):.1f}.."
              f"{max(fps):.1f} fps vs the 30-fps pace (floor): slowest {min(fps) / 30:.2f} x (target: keep up), "
              f"every frame rendered: {m['every_frame_rendered']}"
              + (f"; errors {m['errors']}" if m["errors"] else "") + f" [load {_load()}]")
    return figures


def _burst_figure(fp: bytes, tmp: Path, args) -> dict:
    """A paced session's largest gap while 15 sessions start."""
    from lab.bench import synthesizer_live as live

    g = live.bench_burst_gap(tmp / "burst", fp, 15, "160x120", args.live_seconds)
    gap = g["largest_gap_ms"]
    print(f"a paced 30-fps session (160x120) while 15 sessions start: largest gap between rendered frames "
          f"{gap} ms vs the pace's own 33.3 ms (floor)" + (f": {gap / (1000 / 30):.2f} x" if gap else "")
          + f" (its sender's own largest gap between sends {g['paced_send_gap_ms']} ms)"
          + " (target <= 60 ms); the 15 sessions' starts, opening to first frame written: median "
          f"{g['start_ms_median']} ms, slowest {g['start_ms_max']} ms"
          + (f"; errors {g['errors']}" if g["errors"] else "") + f" [load {_load()}]")
    return {"burst_gap": {**g, "load": _load()}}


def _bench_outputs(animator: FaceAnimator, parts: list[str], args) -> dict:
    """The figures of ``parts`` (replay, live, burst), in that order."""
    import tempfile

    from synthesizer.default_model import default_fingerprint

    fp, figures = default_fingerprint(), {}
    with tempfile.TemporaryDirectory() as tmp:
        if "replay" in parts:
            figures.update(_replay_figure(animator, fp, Path(tmp), args))
        if "live" in parts:
            figures.update(_live_figures(fp, Path(tmp), args))
        if "burst" in parts:
            figures.update(_burst_figure(fp, Path(tmp), args))
    return figures


def _bench_renderer(animator: FaceAnimator, out: dict, args) -> None:
    """BN + deformation per frame, then one renderer flat out per size and anti-aliasing."""
    cpu = bench_cpu(animator)
    out["cpu_ms"] = cpu
    print(f"BN (Eqs. 10-11): {cpu['bn']:.3f} ms/frame; deformation (B @ f): {cpu['deform']:.3f} ms; "
          f"BN + deformation: {cpu['bn'] + cpu['deform']:.3f} ms (target <= 1); "
          f"head rotation + normals: {cpu['rotate+normals']:.3f} ms")
    first = bench_first_frame(animator)
    out["first_frame_ms"] = first
    print(f"a new render engine's first 160x120 frame: {first['cold']:.1f} ms cold, {first['warm']:.1f} ms after its "
          f"warm-up (what a render worker does before it takes sessions) vs {first['later']:.1f} ms a frame after it (floor)")
    for w, h in ((640, 480), (320, 240)):
        for aa in ("fxaa", "none", "msaa") if w == 640 else ("fxaa",):
            fps, cpu_ms = bench_single(animator, w, h, aa, args.seconds)
            out.setdefault(f"single_{w}x{h}_fps", {})[aa] = fps
            out.setdefault(f"single_{w}x{h}_cpu_ms", {})[aa] = cpu_ms
            print(f"one session {w}x{h}, antialias={aa}: {fps:.1f} fps rendered and read back, "
                  f"{cpu_ms:.2f} CPU-ms/frame" + ("  (default; target >= 100)" if (aa, w) == ("fxaa", 640) else ""))
    fps, cpu_ms = bench_single(animator, 640, 480, "fxaa", args.seconds, in_flight=False)
    out["single_640x480_one_at_a_time"] = {"fps": fps, "cpu_ms": cpu_ms}
    print(f"the same, 640x480 fxaa, one frame at a time (posed only once the one before is read back, as before "
          f"issue 13's frame in flight): {fps:.1f} fps, {cpu_ms:.2f} CPU-ms/frame")


PARTS = ("renderer", "replay", "live", "burst")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lab.bench.synthesizer", description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="per measurement")
    parser.add_argument("--sessions", type=int, default=8)
    parser.add_argument("--replay-frames", type=int, default=900, help="length of the replayed recording")
    parser.add_argument("--live-seconds", type=float, default=9.0, help="each live-server measurement")
    parser.add_argument("--only", action="append", choices=PARTS,
                        help="measure only this part (repeatable; default: all): renderer (BN, deformation, one "
                             "renderer flat out), replay (against its floor), live (memory, keep-up), burst (gap)")
    parser.add_argument("--json", default=None, help="also write the figures here")
    args = parser.parse_args(argv)
    parts = args.only or list(PARTS)
    animator = FaceAnimator()
    out: dict = {"load_average_1min": _load().split()[0]}
    print(f"(machine load average {out['load_average_1min']} on {os.cpu_count()} cores)")
    if "renderer" in parts:
        _bench_renderer(animator, out, args)
    out.update(_bench_outputs(animator, parts, args))
    if args.json:
        write_stats_json(args.json, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
