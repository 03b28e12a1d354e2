"""``python -m lab.bench.synthesizer``: the synthesizer's speed on this machine (prints figures).

* one session at 640x480: rendered-and-read-back frames per second (target >= 100), per
  anti-aliasing mode;
* 8 simultaneous sessions at 320x240, a render process (and GL context) each, as the server
  runs them: their total rate flat out (target >= 240 = 8 x 30 fps) and, paced at 30 fps
  each, the rate each keeps;
* BN + deformation per frame (target <= 1 ms), with the head rotation and normals apart.

Timings are wall-clock medians of a few repeats; other work on the machine shows up in them.
"""

from __future__ import annotations

import argparse
import statistics
import time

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
                 seconds: float) -> tuple[float, float]:
    """(frames per second, process CPU ms per frame) for one renderer flat out.

    CPU time per frame (all threads, llvmpipe's included) is the figure that other load on the
    machine disturbs least: with 2 idle cores a frame can take about half of it in wall time.
    """
    r = FrameRenderer(width, height, antialias=antialias, animator=animator)
    try:
        p, pose = _inputs(64)
        r.render(p[0], *pose[0])  # warm-up: shader compile, first allocation
        rates, cpu = [], []
        for _ in range(3):
            n, t0, c0 = 0, time.perf_counter(), time.process_time()
            while time.perf_counter() - t0 < seconds / 3:
                r.render(p[n % 64], *pose[n % 64])
                n += 1
            rates.append(n / (time.perf_counter() - t0))
            cpu.append(1000 * (time.process_time() - c0) / n)
        return statistics.median(rates), statistics.median(cpu)
    finally:
        r.close()


def _session_process(k: int, width: int, height: int, seconds: float, pace_fps: float | None, barrier, rates) -> None:
    r = FrameRenderer(width, height)
    p, pose = _inputs(64, seed=k)
    r.render(p[0], *pose[0])  # start-up (model, GL context, shaders) before the clock starts
    barrier.wait()
    n, t0 = 0, time.perf_counter()
    while (now := time.perf_counter()) - t0 < seconds:
        if pace_fps:
            due = t0 + n / pace_fps
            if due > now:
                time.sleep(due - now)
        r.render(p[n % 64], *pose[n % 64])
        n += 1
    rates[k] = n / (time.perf_counter() - t0)
    r.close()


def bench_sessions(sessions: int, width: int, height: int, seconds: float, pace_fps: float | None) -> list[float]:
    """Per-session achieved fps with ``sessions`` renderers at once, each in its own process as
    the server runs them (flat out, or paced at ``pace_fps``)."""
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    barrier = ctx.Barrier(sessions)
    rates = ctx.Array("d", sessions)
    procs = [ctx.Process(target=_session_process, args=(k, width, height, seconds, pace_fps, barrier, rates))
             for k in range(sessions)]
    for proc in procs:
        proc.start()
    for proc in procs:
        proc.join()
    return list(rates)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lab.bench.synthesizer", description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="per measurement")
    parser.add_argument("--sessions", type=int, default=8)
    parser.add_argument("--json", default=None, help="also write the figures here")
    args = parser.parse_args(argv)
    animator = FaceAnimator()
    out: dict = {}
    cpu = bench_cpu(animator)
    out["cpu_ms"] = cpu
    print(f"BN (Eqs. 10-11): {cpu['bn']:.3f} ms/frame; deformation (B @ f): {cpu['deform']:.3f} ms; "
          f"BN + deformation: {cpu['bn'] + cpu['deform']:.3f} ms (target <= 1); "
          f"head rotation + normals: {cpu['rotate+normals']:.3f} ms")
    try:
        load = open("/proc/loadavg").read().split()[0]
    except OSError:
        load = "?"
    out["load_average_1min"] = load
    print(f"(machine load average {load} on {__import__('os').cpu_count()} cores)")
    out["single_640x480_fps"], out["single_640x480_cpu_ms"] = {}, {}
    for w, h in ((640, 480), (320, 240)):
        for aa in ("fxaa", "none", "msaa") if w == 640 else ("fxaa",):
            fps, cpu_ms = bench_single(animator, w, h, aa, args.seconds)
            out.setdefault(f"single_{w}x{h}_fps", {})[aa] = fps
            out.setdefault(f"single_{w}x{h}_cpu_ms", {})[aa] = cpu_ms
            print(f"one session {w}x{h}, antialias={aa}: {fps:.1f} fps rendered and read back, "
                  f"{cpu_ms:.2f} CPU-ms/frame" + ("  (default; target >= 100)" if (aa, w) == ("fxaa", 640) else ""))
    flat = bench_sessions(args.sessions, 320, 240, args.seconds, None)
    paced = bench_sessions(args.sessions, 320, 240, args.seconds, 30.0)
    out[f"{args.sessions}_sessions_320x240"] = {"flat_out_total_fps": sum(flat), "flat_out_each": flat,
                                               "paced_30fps_each": paced}
    print(f"{args.sessions} sessions 320x240 flat out: {sum(flat):.1f} fps total "
          f"(target >= {30 * args.sessions}); each {min(flat):.1f}..{max(flat):.1f}")
    print(f"{args.sessions} sessions 320x240 paced at 30 fps: each keeps {min(paced):.1f}..{max(paced):.1f} fps")
    if args.json:
        write_stats_json(args.json, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
