"""Each probe's numbers as report rows: (figure, target, measured, PASS/FAIL)."""

from __future__ import annotations

from dataclasses import dataclass

from .bad_inputs import Outcome
from .fuzz import FuzzResult

GAP_TARGET_MS = 60.0  # issue 12, item 6: largest frame gap of a paced session during a burst
LEAK_SLACK_MIB = 25.0  # memory may grow this much from one burst to the next (allocator noise)
FD_SLACK = 4  # descriptors: which process holds a session's files shifts by a few
PLAYABLE_SLACK = 30  # "playable up to about the last frame": at most 1 s at 30 fps missing
HANDSHAKE_LOCKOUT_TARGET_S = 1.0  # pending handshakes take no session slot: accepted at once
STALL_LOCKOUT_TARGET_S = 10.0  # stalled sessions end after a few seconds


@dataclass(frozen=True)
class Row:
    probe: str
    figure: str
    target: str
    measured: str
    ok: bool

    def cells(self) -> list[str]:
        return [self.probe, self.figure, self.target, self.measured, "PASS" if self.ok else "**FAIL**"]


def fuzz_rows(r: FuzzResult, wanted_cases: int) -> list[Row]:
    return [
        Row("fuzz", "streams decoded (random, mutated, truncated; whole, in random chunks, every 10th byte by byte)",
            f">= {wanted_cases:,}", f"{r.cases:,} ({r.bytes_fed / 1e6:.1f} MB, {r.seconds:.0f} s)", r.cases >= wanted_cases),
        Row("fuzz", "crashes (an exception other than RemoteProtocolError)", "0", str(r.crashes), r.crashes == 0),
        Row("fuzz", "hangs (more events than bytes)", "0", str(r.hangs), r.hangs == 0),
        Row("fuzz", "chunking disagreements (verdict or events differ between splits)", "0", str(r.disagreements),
            r.disagreements == 0),
    ]


def server_fuzz_rows(r: dict) -> list[Row]:
    crashes = r["tracebacks_logged"] + r["handler_crashes_logged"]
    return [
        Row("fuzz", "fuzz streams sent to a real server, one connection each", "server up, no crash logged, "
            "serves on", f"{r['cases']} in {r['seconds']:.0f} s: {'up' if r['server_alive'] else 'DOWN'}, "
            f"{crashes} crashes logged, next session {'accepted' if r['accepted_after'] else 'NOT accepted'}",
            r["server_alive"] and crashes == 0 and r["accepted_after"]),
    ]


def names_rows(r: dict) -> list[Row]:
    return [Row("fuzz", "random session names (separators, dot runs, absolute paths, any text): outputs "
                "outside the output folder", "0", f"{r['escapes']} in {r['cases']:,}", r["escapes"] == 0)]


def _gap_text(gap: float | None, r: dict) -> str:
    """The server's largest gap, and its paced sender's own largest gap between sends (the floor the client sets)."""
    send = r.get("paced_send_gap_ms")
    return ("n/a" if gap is None else f"{gap:.0f} ms") + ("" if send is None else f" (sent with gaps up to {send:.0f} ms)")


def flood_rows(f: dict) -> list[Row]:
    if "error" in f:
        return [Row("flood", "paced session", "accepted", f["error"], False)]
    gap = f["largest_gap_ms"]
    b, bursts = f["before"], f["bursts"]
    last = bursts[-1]["after"]
    grew = [bursts[i]["after"]["mib"] - bursts[i - 1]["after"]["mib"] for i in range(1, len(bursts))]
    return [
        Row("flood", f"hostile connections (6 kinds), {len(bursts)} bursts, each as fast as the client can", "all made",
            " and ".join(f"{f['connections']:,} in {x['seconds']:.1f} s" for x in bursts)
            + f" ({sum(x['client_failures'] for x in bursts)} failed"
            + "".join(f"; {k} x{n}" for x in bursts for k, n in x.get("failure_kinds", {}).items()) + ")",
            all(x["client_failures"] == 0 for x in bursts)),
        Row("flood", "server alive, a new session accepted afterwards", "yes",
            f"{'alive' if f['server_alive'] else 'DEAD'}, {'accepted' if f['accepted_after'] else 'not accepted'}",
            f["server_alive"] and f["accepted_after"]),
        Row("flood", "server memory, PSS of its process group (MiB): idle / before / peak, after each burst",
            f"no growth from burst to burst (<= {LEAK_SLACK_MIB:.0f})",
            f"{f['idle']['mib']:.0f} / {b['mib']:.0f} / "
            + ", ".join(f"{x['peak']['mib']:.0f} then {x['after']['mib']:.0f}" for x in bursts),
            all(g <= LEAK_SLACK_MIB for g in grew)),
        Row("flood", "open file descriptors (processes) of the group: before, after each burst",
            f"after <= before + {FD_SLACK}", f"{b['fds']} ({b['processes']}); "
            + ", ".join(f"{x['after']['fds']} ({x['after']['processes']}) settled in {x['settle_seconds']:.0f} s"
                        for x in bursts), last["fds"] <= b["fds"] + FD_SLACK),
        Row("flood", "paced 30-fps session through both bursts: largest gap between rendered frames "
            "(the server's max_gap_ms)", f"<= {GAP_TARGET_MS:.0f} ms", _gap_text(gap, f),
            gap is not None and gap <= GAP_TARGET_MS),
        Row("flood", "paced session: frames rendered / sent", "all",
            f"{f['paced_frames_rendered']} / {f['paced_frames_sent']}", f["paced_frames_rendered"] == f["paced_frames_sent"]),
    ]


def burst_rows(r: dict) -> list[Row]:
    if "error" in r:
        return [Row("flood", "paced session", "accepted", r["error"], False)]
    gap = r["largest_gap_ms"]
    return [Row("flood", f"paced 30-fps session: largest gap between rendered frames while {r['sessions']} honest "
                "sessions start at once (issue 12, item 6; the server's max_gap_ms)", f"<= {GAP_TARGET_MS:.0f} ms",
                _gap_text(gap, r) + f" ({r['accepted']} of {r['sessions']} accepted)",
                gap is not None and gap <= GAP_TARGET_MS)]


def beside_flat_out_rows(r: dict) -> list[Row]:
    if "error" in r:
        return [Row("flood", "paced session beside flat-out ones", "accepted", r["error"], False)]
    gap, n = r["largest_gap_ms"], r["flat"]
    return [
        Row("flood", f"paced 30-fps session beside {n} sessions sent flat out ({r['frames']} frames each at once), "
            "one render worker: largest gap between rendered frames", f"<= {GAP_TARGET_MS:.0f} ms",
            _gap_text(gap, r), gap is not None and gap <= GAP_TARGET_MS),
        Row("flood", "the flat-out sessions: frames rendered of those sent", "all",
            ", ".join(f"{x} / {r['frames']}" for x in r["flat_rendered"]) + f" ({r['accepted']} of {n} accepted)",
            r["accepted"] == n and all(x == r["frames"] for x in r["flat_rendered"])),
    ]


def lockout_rows(results: list[dict]) -> list[Row]:
    rows = []
    for r in results:
        target = HANDSHAKE_LOCKOUT_TARGET_S if r["kind"] == "handshake" else STALL_LOCKOUT_TARGET_S
        what = "a header a byte a second" if r["kind"] == "handshake" else "a header, then a frame every 3 s"
        seconds = r["accepted_after_s"]
        again = "reconnecting when dropped" if r.get("reconnect", True) else "once each"
        rows.append(Row("slow clients", f"{r['drippers']} clients sending {what} ({again}): time until a real "
                        "session is accepted", f"<= {target:.0f} s",
                        f"not within {r['give_up_s']:.0f} s" if seconds is None else f"{seconds:.1f} s",
                        seconds is not None and seconds <= target))
    return rows


def hard_stop_rows(results: list[dict]) -> list[Row]:
    rows = []
    for r in results:
        if "error" in r:
            rows.append(Row("hard stop", r["mode"], "session accepted", r["error"], False))
            continue
        rendered, playable = r["frames_rendered"], r["frames_playable"]
        ok = rendered > 0 and playable >= rendered - PLAYABLE_SLACK
        measured = f"{playable} of {rendered} rendered frames playable"
        if "left_running" in r:
            measured += (f"; {r['left_running']} of {r['render_processes_before']} child processes left running"
                         + (f" {r.get('gone_after_s', 0):.0f} s after" if r["left_running"] else
                            f" (all gone {r.get('gone_after_s', 0):.1f} s after)"))
            ok = ok and r["left_running"] == 0
        if "answers_after" in r:
            measured += f"; {r['how']}; server {'answers' if r['answers_after'] else 'does NOT answer'} new sessions"
            ok = ok and r["answers_after"]
        rows.append(Row("hard stop", r["mode"], f"playable >= rendered - {PLAYABLE_SLACK}"
                        + ("; nothing left running" if "left_running" in r else "; still serving"), measured, ok))
    return rows


def bad_input_rows(outcomes: list[Outcome]) -> list[Row]:
    clean = sum(o.clean for o in outcomes)
    rows = [Row("bad input", "cases tried / with one clean line and a non-zero exit", "all clean",
                f"{len(outcomes)} / {clean}", clean == len(outcomes))]
    for o in outcomes:
        if not o.clean:
            rows.append(Row("bad input", o.case.name, "one clean line, exit > 0", o.verdict
                            + (f": {o.error_lines[0][:90]}" if o.error_lines else ""), False))
    return rows
