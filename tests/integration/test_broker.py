"""Sessions through a real NATS broker (Debian's nats-server on loopback ports): the analyzer with
--publish, synthesizers with --nats sharing one queue group, a tap on the sessions' subjects.

Clips are short (``--max-frames``), or paced at 10 fps and stopped (SIGTERM, a clean stop) as soon
as what the test shows has happened, so each test takes seconds even on a loaded machine."""

from __future__ import annotations

import json
import signal
import subprocess
import sys

import pytest

from broker_helpers import BrokerSynthesizer, NatsServer, Tap, needs_nats
from loopback_helpers import ACCEPTED_FIRST, count_video_frames, run_analyzer, start_analyzer, wait_until
from protocol.broker import EndMessage, FramesMessage, HeaderMessage, parse_session_message
from protocol.recording import read_recording

pytestmark = needs_nats


@pytest.fixture
def broker(tmp_path):
    server = NatsServer(tmp_path / "nats").start()
    yield server
    server.stop(signal.SIGKILL)


@pytest.fixture
def synthesizers(broker):
    started: list[BrokerSynthesizer] = []

    def make(out, *extra: str, workers: str = "thread") -> BrokerSynthesizer:
        # render threads: several render processes starting at once on a loaded 2-core machine
        # would make these tests about process start-up, not the broker (the first test uses them)
        # and an idle timeout and stall window past a loaded machine's landmarker start-up (the analyzer
        # announces its session first; over TCP as here, 5 s without frames would end it as stalled)
        s = BrokerSynthesizer(broker, out, [*extra, "--workers", workers, "--idle-timeout", "30",
                                            "--stall-window", "30"]).start()
        started.append(s)
        return s

    yield make
    for s in started:
        s.stop(signal.SIGKILL, timeout=10)


def _stats(path) -> dict:
    return json.loads(path.read_text())


def _rendered(out) -> dict[str, int]:
    """Session id -> frames in its MP4, for every session a synthesizer wrote under ``out``."""
    return {p.name[:-len(".mp4")]: count_video_frames(p) for p in sorted(out.glob("*.mp4"))}


def _csv_rows(out, session_id: str | None = None) -> int:
    pattern = f"{session_id}.faps.csv" if session_id else "*.faps.csv"
    return sum(max(0, len(p.read_text().splitlines()) - 1) for p in out.glob(pattern))


def test_one_session_end_to_end_through_the_broker(tmp_path, broker, synthesizers, sample_clip):
    out = tmp_path / "sessions"
    synth = synthesizers(out, workers="process")
    tap = Tap(broker.url).start()
    try:
        res = run_analyzer(str(sample_clip), "--publish", broker.url, "--max-frames", "40", *ACCEPTED_FIRST,
                           "--record", str(tmp_path / "a.nb"), "--stats-json", str(tmp_path / "a.json"))
        assert res.returncode == 0, res.stderr
        wait_until(lambda: _csv_rows(out) >= 40, 60, "the session's 40 frames rendered")
    finally:
        tap.close()
    log = synth.stop(signal.SIGINT)
    stats = _stats(tmp_path / "a.json")
    [sid] = stats["network"]["session_ids"]
    assert stats["frames"] == stats["network"]["sent"] == 40

    # On the session's subject: its header, then every frame in order, then its end; the frames are
    # the recording's, byte for byte (and the header is the recording's: no token either way).
    recording = read_recording(tmp_path / "a.nb")
    messages = [parse_session_message(m, recording.header.frame_bytes) for m in tap.messages[sid]]
    assert isinstance(messages[0], HeaderMessage) and messages[0].raw == recording.header.encode()
    assert isinstance(messages[-1], EndMessage)
    batches = messages[1:-1]
    assert all(isinstance(m, FramesMessage) for m in batches)
    assert [m.first for m in batches] == [sum(b.count for b in batches[:i]) for i in range(len(batches))]
    assert b"".join(m.data for m in batches) == b"".join(recording.raw_frames)

    # One synthesizer rendered it whole, under the session's own id, and says it ended as it should.
    assert _rendered(out) == {sid: 40}, log
    assert f"{sid}: 40 frames, peer closed the stream" in log


def test_two_synthesizers_share_four_analyzers(tmp_path, broker, synthesizers, sample_clip):
    outs = [tmp_path / "first", tmp_path / "second"]
    made = [synthesizers(out, "--max-sessions", "2") for out in outs]
    assert broker.queue_members() == 2
    procs = [start_analyzer(str(sample_clip), "--publish", broker.url, "--max-frames", "30", "--realtime",
                            *ACCEPTED_FIRST, "--session-name", f"s{i}", "--stats-json", str(tmp_path / f"s{i}.json"))
             for i in range(4)]
    outputs = []
    for p in procs:
        outputs.append(p.communicate(timeout=240)[0])
        assert p.returncode == 0, outputs[-1]
    stats = [_stats(tmp_path / f"s{i}.json") for i in range(4)]
    ids = [s["network"]["session_ids"] for s in stats]
    assert all(len(i) == 1 for i in ids), (ids, outputs, [s.stop() for s in made])  # one session each
    wait_until(lambda: sum(_csv_rows(o) for o in outs) >= sum(s["frames"] for s in stats), 60, "every frame rendered")
    rendered = [_rendered(o) for o in outs]
    for (sid,), s in zip(ids, stats):
        where = [r[sid] for r in rendered if sid in r]
        assert where == [s["frames"]], (sid, rendered)  # by exactly one synthesizer, every frame
    assert sorted(k for r in rendered for k in r) == sorted(i for (i,) in ids)  # and nothing else
    print("sessions per synthesizer:", [len(r) for r in rendered])


def test_a_killed_synthesizer_hands_its_sessions_on_and_the_others_go_on(tmp_path, broker, synthesizers, long_clip):
    """X takes A's session and, full at one session, leaves the group, so B's goes to Y.  X is killed
    (SIGKILL) mid-session: A's analyzer finds no renderer, announces a fresh session, and Y takes it;
    B's session on Y goes on untouched."""
    x_out, y_out = tmp_path / "x", tmp_path / "y"
    x = synthesizers(x_out, "--max-sessions", "1")
    paced = ("--realtime", "--fps", "10")
    a = start_analyzer(str(long_clip), *paced, "--publish", broker.url, "--session-name", "a",
                       "--record", str(tmp_path / "a.nb"), "--stats-json", str(tmp_path / "a.json"))
    b = None
    try:
        wait_until(lambda: _csv_rows(x_out) > 0, 90, "A's session rendered on X")
        # Y only once X has left: Y's start waits for the group to grow, and X leaving meanwhile (a
        # moment after its first frame, later on a loaded machine) would hide Y's joining from it.
        wait_until(lambda: broker.queue_members() == 0, 20, "X, full, out of the queue group")
        synthesizers(y_out)
        assert broker.queue_members() == 1  # Y alone takes the next announcement
        b = start_analyzer(str(long_clip), *paced, "--publish", broker.url, "--session-name", "b",
                           "--stats-json", str(tmp_path / "b.json"))
        wait_until(lambda: _csv_rows(y_out) > 0, 90, "B's session rendered on Y")
        x.proc.send_signal(signal.SIGKILL)
        x.proc.wait(20)
        wait_until(lambda: len(list(y_out.glob("*-a-*.faps.csv"))) == 1 and _csv_rows(y_out) > 0, 60,
                   "A's fresh session taken by Y")
        rows_a = lambda: sum(_csv_rows(y_out, p.name[:-len(".faps.csv")]) for p in y_out.glob("*-a-*.faps.csv"))
        wait_until(lambda: rows_a() > 5, 60, "A's frames rendered on Y")
        for p in (a, b):
            p.send_signal(signal.SIGTERM)
        for p in (a, b):
            output, _ = p.communicate(timeout=120)
            assert p.returncode == 0, output
    finally:
        for p in (a, b):
            if p is not None and p.poll() is None:
                p.kill()
    sa, sb = _stats(tmp_path / "a.json"), _stats(tmp_path / "b.json")
    assert sa["frames"] == len(read_recording(tmp_path / "a.nb").frames)  # A's analysis never stopped
    assert len(sa["network"]["session_ids"]) == 2  # X's, then a fresh one on Y
    [b_id] = sb["network"]["session_ids"]  # B was never interrupted ...
    wait_until(lambda: _csv_rows(y_out, b_id) >= sb["network"]["sent"], 60, "B's frames rendered")
    rendered = _rendered(y_out)
    assert rendered[b_id] == sb["network"]["sent"]  # ... and every frame it sent was rendered
    assert rendered[sa["network"]["session_ids"][1]] > 5
    assert _rendered(x_out)[sa["network"]["session_ids"][0]] > 0  # X's video of A, killed, still plays


def test_the_broker_restarted(tmp_path, broker, synthesizers, long_clip):
    """The broker goes away mid-session and comes back on the same port: the analyzer keeps analysing
    and recording throughout, and once both ends are back it publishes a fresh session, rendered."""
    out = tmp_path / "sessions"
    synthesizers(out)
    a = start_analyzer(str(long_clip), "--realtime", "--fps", "10", "--publish", broker.url,
                       "--record", str(tmp_path / "a.nb"), "--stats-json", str(tmp_path / "a.json"))
    try:
        wait_until(lambda: _csv_rows(out) > 0, 90, "the first session's frames")
        broker.stop(signal.SIGKILL)
        wait_until(lambda: len(list(out.glob("*.mp4"))) == 1 and a.poll() is None, 5, "the analyzer still running")
        broker.start()
        wait_until(lambda: len(list(out.glob("*.faps.csv"))) == 2 and _csv_rows(out) > 0, 90,
                   "a fresh session after the restart")
        first = sorted(out.glob("*.faps.csv"))[0]  # ids begin with their date-time
        wait_until(lambda: _csv_rows(out) > _csv_rows(out, first.name[:-len(".faps.csv")]) + 5, 60,
                   "the fresh session's frames")
        a.send_signal(signal.SIGTERM)
        output, _ = a.communicate(timeout=120)
        assert a.returncode == 0, output
    finally:
        if a.poll() is None:
            a.kill()
    stats = _stats(tmp_path / "a.json")
    assert stats["frames"] == len(read_recording(tmp_path / "a.nb").frames)  # analysis and recording never stopped
    first_id, second_id = stats["network"]["session_ids"]
    rendered = _rendered(out)
    assert set(rendered) == {first_id, second_id}
    assert rendered[first_id] > 0 and rendered[second_id] > 5  # the first video closed playable, the second goes on
    assert stats["network"]["dropped_offline"] > 0  # frames made while no session was up: counted, not replayed
    assert sum(rendered.values()) <= stats["network"]["sent"]


def test_the_token_and_tls_are_the_broker_s_own(tmp_path, token_file, tls_certificate, sample_clip):
    """Issue 12's credentials through the broker: nats-server's token and TLS.  With them a session goes
    through; without the token the broker refuses the analyzer (exit 5, one line, the recording whole)
    and a synthesizer (exit 2, one line)."""
    token_path, token = token_file
    cert, key = tls_certificate
    broker = NatsServer(tmp_path / "nats", token=token, tls=(cert, key)).start()
    out = tmp_path / "sessions"
    synth = BrokerSynthesizer(broker, out, ["--nats-token-file", str(token_path), "--nats-tls-ca", str(cert),
                                            "--workers", "thread"])
    try:
        synth.start()
        res = run_analyzer(str(sample_clip), "--publish", broker.url, "--token-file", str(token_path),
                           "--tls-ca", str(cert), "--max-frames", "20", *ACCEPTED_FIRST,
                           "--stats-json", str(tmp_path / "ok.json"))
        assert res.returncode == 0, res.stderr
        [sid] = _stats(tmp_path / "ok.json")["network"]["session_ids"]
        wait_until(lambda: _csv_rows(out, sid) == 20, 60, "the session rendered")

        res = run_analyzer(str(sample_clip), "--publish", broker.url, "--tls-ca", str(cert), "--max-frames", "10",
                           "--record", str(tmp_path / "refused.nb"))
        assert res.returncode == 5
        assert "the broker refused our credentials" in res.stderr.strip().splitlines()[-1]
        assert len(read_recording(tmp_path / "refused.nb").frames) == 10
        assert token not in res.stderr + res.stdout

        lone = subprocess.run([sys.executable, "-m", "synthesizer", "serve", "--nats", broker.url, "--nats-tls-ca",
                               str(cert), "--out", str(tmp_path / "lone")], capture_output=True, text=True, timeout=120)
        assert lone.returncode == 2
        assert lone.stderr.strip().splitlines()[-1].startswith("synthesizer serve --nats: the broker refused our credentials")
    finally:
        synth.stop(signal.SIGKILL, timeout=10)
        broker.stop(signal.SIGKILL)
