"""Both real processes over loopback TCP: the analyzer on a real clip, the synthesizer server.

A counting relay sits between them so the tests see the exact bytes on the wire.
"""

from __future__ import annotations

import csv
import json
import signal

import numpy as np
import pytest

from analyzer.sources import read_video_frames
from protocol.decoder import NEED_DATA, FrameReceived, HeaderReceived, ReplyDecoder, StreamDecoder, StreamEnded, iter_events
from protocol.frame import FRAME_SIZE
from protocol.reply import Accept
from protocol.model import FapSynthesizer, load_default_model
from protocol.recording import read_recording
from protocol.vocabulary import EXPRESSIONS

from loopback_helpers import ACCEPTED_FIRST, CountingRelay, count_video_frames, run_analyzer, start_analyzer, wait_until


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _decode_stream(data: bytes):
    events = list(iter_events([bytes(data), b""]))
    headers = [e for e in events if isinstance(e, HeaderReceived)]
    frames = [e for e in events if isinstance(e, FrameReceived)]
    ended = [e for e in events if isinstance(e, StreamEnded)]
    return headers, frames, ended


def _sessions(out):
    return sorted(out.glob("*.mp4"))


def _csv_rows(out) -> int:
    """Frames a server has rendered so far, by the rows of its sessions' FAP CSVs (less the header)."""
    return sum(max(0, len(p.read_text().splitlines()) - 1) for p in out.glob("*.faps.csv"))


def test_one_session_end_to_end(tmp_path, synthesizer_factory, sample_clip):
    out = tmp_path / "sessions"
    synth = synthesizer_factory(out=out)
    relay = CountingRelay(synth.port)
    try:
        res = run_analyzer(str(sample_clip), "--connect", f"127.0.0.1:{relay.port}", "--csv", str(tmp_path / "a.csv"),
                           "--record", str(tmp_path / "a.nb"), "--stats-json", str(tmp_path / "a.json"))
        assert res.returncode == 0, res.stderr
        log = synth.stop(signal.SIGINT)
    finally:
        relay.close()
    stats = json.loads((tmp_path / "a.json").read_text())
    n = stats["frames"]
    assert n > 30

    # On the wire: one header, then exactly 9 bytes per analysed frame, nothing else.
    assert len(relay.sent_by_client) == 1
    wire = bytes(relay.sent_by_client[0])
    headers, frames, ended = _decode_stream(wire)
    assert len(headers) == 1 and len(frames) == n and ended[0].truncated_bytes == 0
    header_len = len(headers[0].header.encode())
    assert len(wire) == header_len + FRAME_SIZE * n
    assert headers[0].header.model_fingerprint == load_default_model().fingerprint

    # The recording is the same bytes.
    assert (tmp_path / "a.nb").read_bytes() == wire

    # The synthesizer accepted, rendered one video frame and one FAP row per frame.
    mp4s = _sessions(out)
    assert len(mp4s) == 1, log
    assert count_video_frames(mp4s[0]) == n
    fap_rows = _rows(mp4s[0].with_suffix("").with_suffix(".faps.csv"))
    assert len(fap_rows) == n

    # The reconstructed FAPs are the synthesis BN applied to the received probabilities.
    synth_bn = FapSynthesizer(load_default_model())
    received = np.array([f.frame.probabilities for f in frames])
    for row, p in zip(fap_rows, received):
        expected = synth_bn.fap_values(p)
        for fap, value in expected.items():
            assert float(row[f"fap_{fap}"]) == pytest.approx(value, abs=6e-4)  # CSV keeps 3 decimals
        assert expected[41] == pytest.approx(float(row["fap_41"]), abs=6e-4)  # the never-measured cheeks too

    # The analyzer's own CSV agrees with what was sent, within the codec's bound.
    rows = _rows(tmp_path / "a.csv")
    assert len(rows) == n
    sent = np.array([[float(r[f"p_{e}"]) for e in EXPRESSIONS] for r in rows])
    assert np.abs(sent - received).max() <= (5 / 6) / 255 + 1e-9


def test_reply_is_accept(tmp_path, synthesizer_factory, sample_clip):
    """The synthesizer answers the header with Accept before frames flow."""
    import socket

    from protocol.header import SessionHeader

    synth = synthesizer_factory()
    header = SessionHeader(fps=30.0, model_fingerprint=load_default_model().fingerprint, session_name="probe")
    with socket.create_connection(("127.0.0.1", synth.port), timeout=10) as s:
        s.sendall(header.encode())
        decoder = ReplyDecoder()
        reply = NEED_DATA
        while reply is NEED_DATA:
            data = s.recv(4096)
            assert data, "synthesizer closed without replying"
            decoder.receive_data(data)
            reply = decoder.next_event()
        assert isinstance(reply, Accept)


def test_two_analyzers_stream_to_one_synthesizer(tmp_path, synthesizer_factory, sample_clip):
    out = tmp_path / "sessions"
    synth = synthesizer_factory(out=out)
    procs = [start_analyzer(str(sample_clip), "--connect", f"127.0.0.1:{synth.port}", *ACCEPTED_FIRST,
                            "--session-name", f"s{i}", "--stats-json", str(tmp_path / f"s{i}.json")) for i in range(2)]
    outputs = [p.communicate(timeout=240)[0] for p in procs]
    for p, output in zip(procs, outputs):
        assert p.returncode == 0, output
    log = synth.stop(signal.SIGINT)
    mp4s = _sessions(out)
    assert len(mp4s) == 2, "\n".join([log, *outputs])
    stats = [json.loads((tmp_path / f"s{i}.json").read_text()) for i in range(2)]
    expected = sorted(s["frames"] for s in stats)
    assert sorted(count_video_frames(m) for m in mp4s) == expected, "\n".join([log, *outputs, *map(str, stats)])


def test_synthesizer_restart_mid_session(tmp_path, synthesizer_factory, long_clip):
    """The synthesizer goes away mid-session; the analyzer keeps analysing, reconnects, sends a fresh header.

    The clip is paced at 10 fps (about a minute: long enough for a slow restart on a loaded
    machine), and the analyzer is stopped (SIGTERM, a clean stop) as soon as the second server
    renders frames: that is all the restart has to show."""
    first, second = tmp_path / "first", tmp_path / "second"
    synth = synthesizer_factory(out=first)
    port = synth.port
    analyzer = start_analyzer(str(long_clip), "--realtime", "--fps", "10", "--connect", f"127.0.0.1:{port}",
                              "--stats-json", str(tmp_path / "a.json"), "--record", str(tmp_path / "a.nb"))
    try:
        # Let the first session get going, then restart the server on the same port.
        wait_until(lambda: _csv_rows(first) > 0, 60, "the first session's frames")
        logs = [synth.stop(signal.SIGTERM)]
        synth2 = synthesizer_factory(port=port, out=second)
        wait_until(lambda: _csv_rows(second) > 0 or analyzer.poll() is not None, 120, "the second session's frames")
        analyzer.send_signal(signal.SIGTERM)
        output, _ = analyzer.communicate(timeout=120)
        assert analyzer.returncode == 0, output
        logs.append(synth2.stop(signal.SIGINT))
    finally:
        if analyzer.poll() is None:
            analyzer.kill()
    total = json.loads((tmp_path / "a.json").read_text())["frames"]
    assert total == len(read_recording(tmp_path / "a.nb").frames)  # analysis never stopped
    n1 = count_video_frames(_sessions(first)[0])
    n2 = count_video_frames(_sessions(second)[0])
    assert n1 > 0 and n2 > 0, "\n".join([*logs, output])  # the second server got a fresh, accepted header and frames
    assert n1 + n2 <= total


def test_replay_renders_the_same_as_live(tmp_path, synthesizer_factory, sample_clip):
    import subprocess
    import sys

    out = tmp_path / "sessions"
    synth = synthesizer_factory(out=out)
    res = run_analyzer(str(sample_clip), "--connect", f"127.0.0.1:{synth.port}", "--record", str(tmp_path / "a.nb"),
                       "--max-frames", "40", *ACCEPTED_FIRST)
    assert res.returncode == 0, res.stderr
    synth.stop(signal.SIGINT)
    live = _sessions(out)[0]
    replay = tmp_path / "replay.mp4"
    r = subprocess.run([sys.executable, "-m", "synthesizer", "replay", str(tmp_path / "a.nb"), "--out", str(replay),
                        "--size", "160x120"], capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr

    a, b = read_video_frames(live), read_video_frames(replay)
    assert len(a) == len(b) == 40
    for i, (x, y) in enumerate(zip(a, b)):
        assert np.array_equal(x, y), f"frame {i} differs"
