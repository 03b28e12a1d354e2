"""The reliability probes' own parts: the fuzzer finds a chunking-dependent decoder, the bad-input
classifier, the crafted huge PNG, frames counted playable, and rows that fail when they should."""

from __future__ import annotations

import cv2
import pytest

from lab.evaluation.reliability import fuzz
from lab.evaluation.reliability.bad_inputs import Case, Outcome, error_lines, huge_png
from lab.evaluation.reliability.processes import playable_frames
from lab.evaluation.reliability.verdicts import beside_flat_out_rows, flood_rows, hard_stop_rows
from protocol.asset_dir import asset_path
from protocol.decoder import StreamDecoder
from protocol.errors import RemoteProtocolError


def test_fuzzing_the_real_decoders_finds_nothing():
    result = fuzz.run_fuzz(150, seed=3)
    assert result.cases == 150 and result.bytes_fed > 0
    assert (result.crashes, result.hangs, result.disagreements) == (0, 0, 0)
    assert 0 < result.rejected < 150  # both verdicts occur: the cases are neither all valid nor all garbage


class _ChunkingDependentDecoder(StreamDecoder):
    """Refuses a stream whose first chunk is short: a verdict that depends on how bytes arrive."""

    def receive_data(self, data):
        if self.offset == 0 and not self.buffered and 0 < len(data) < 8:
            self._short_first = True
        super().receive_data(data)

    def _parse_one(self):
        if getattr(self, "_short_first", False):
            raise RemoteProtocolError(0, "short first chunk")
        return super()._parse_one()


class _CrashingDecoder(StreamDecoder):
    def _parse_one(self):
        if self.buffered > 50:
            raise IndexError("a bug")
        return super()._parse_one()


def test_the_fuzzer_reports_a_chunking_dependent_decoder_and_a_crashing_one(monkeypatch):
    monkeypatch.setattr(fuzz, "StreamDecoder", _ChunkingDependentDecoder)
    assert fuzz.run_fuzz(100, seed=3).disagreements > 0
    monkeypatch.setattr(fuzz, "StreamDecoder", _CrashingDecoder)
    result = fuzz.run_fuzz(100, seed=3)
    assert result.crashes > 0 and "IndexError" in result.examples[0]


def test_error_lines_skip_log_lines_and_argparse_usage():
    stderr = ("2026-12-15 00:50:02,541 WARNING synthesizer.session: something\n"
              "usage: python -m synthesizer serve [-h] [--listen LISTEN]\n"
              "                                   [--out OUT]\n"
              "python -m synthesizer serve: error: argument --max-sessions: must be at least 1\n")
    assert error_lines(stderr) == ["python -m synthesizer serve: error: argument --max-sessions: must be at least 1"]


@pytest.mark.parametrize("code, lines, traceback, verdict", [
    (2, ["x: error: bad"], False, "clean"),
    (0, [], False, "exit 0"),
    (-11, [], False, "killed by signal 11"),
    (None, [], False, "hung (killed at the time limit)"),
    (1, ["Traceback ...", "ValueError"], True, "traceback"),
    (3, ["[mov @ 0x1] moov atom not found", "x: error: no video"], False, "2 error lines"),
])
def test_outcome_verdicts(code, lines, traceback, verdict):
    outcome = Outcome(Case("c", ("x",)), code, lines, traceback, 0.1)
    assert outcome.verdict == verdict and outcome.clean == (verdict == "clean")


def test_the_crafted_huge_png_is_a_valid_png_of_its_size(tmp_path):
    image = cv2.imread(str(huge_png(tmp_path / "big.png", side=300)), cv2.IMREAD_UNCHANGED)
    assert image is not None and image.shape == (300, 300)


def test_playable_frames_counts_what_a_player_decodes(tmp_path):
    clip = asset_path("single_face.mp4")
    whole = playable_frames(clip)
    assert whole > 10
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(clip.read_bytes()[:len(clip.read_bytes()) // 2])
    assert playable_frames(cut) < whole  # an MP4 cut short loses frames (here: its index, so all)
    assert playable_frames(tmp_path / "absent.mp4") == 0


def test_rows_fail_when_the_figures_miss_their_targets():
    kill = {"mode": "kill -9", "frames_rendered": 90, "frames_playable": 0, "left_running": 2,
            "render_processes_before": 3}
    assert not hard_stop_rows([kill])[0].ok
    assert hard_stop_rows([dict(kill, frames_playable=88, left_running=0)])[0].ok
    m = {"mib": 100.0, "fds": 40, "processes": 3}
    burst = {"seconds": 1.0, "peak": m, "after": m, "settle_seconds": 2.0, "client_failures": 0}
    flood = {"connections": 1000, "server_alive": True, "accepted_after": True, "idle": m, "before": m,
             "bursts": [burst, dict(burst, after={"mib": 100.0, "fds": 41, "processes": 3})],
             "largest_gap_ms": 170.0, "paced_frames_rendered": 300,
             "paced_frames_sent": 300}
    verdicts = {r.figure.split(":")[0]: r.ok for r in flood_rows(flood)}
    gap = next(k for k in verdicts if k.startswith("paced 30-fps session through"))
    assert not verdicts[gap] and all(v for k, v in verdicts.items() if k != gap)
    flood["bursts"][1]["after"] = {"mib": 180.0, "fds": 90, "processes": 3}  # a leak: grows with each burst
    verdicts = {r.figure.split(":")[0]: r.ok for r in flood_rows(flood)}
    assert not verdicts["server memory, PSS of its process group (MiB)"]
    assert not verdicts["open file descriptors (processes) of the group"]


def test_the_flat_out_rows_fail_on_a_long_gap_or_a_lost_frame():
    ok = {"flat": 3, "frames": 300, "accepted": 3, "flat_rendered": [300, 300, 300], "largest_gap_ms": 45.0}
    assert all(r.ok for r in beside_flat_out_rows(ok))
    gap, frames = beside_flat_out_rows(dict(ok, largest_gap_ms=75.0))
    assert not gap.ok and frames.ok
    gap, frames = beside_flat_out_rows(dict(ok, flat_rendered=[300, 299, 300]))
    assert gap.ok and not frames.ok
    assert not beside_flat_out_rows({"error": "not accepted"})[0].ok


def test_a_refused_paced_session_is_the_probes_error_and_the_server_is_stopped(monkeypatch, tmp_path):
    from lab.evaluation.reliability import flood

    class FakeServer:
        port, stopped = 1, 0

        def stop(self):
            self.stopped += 1

    class RefusedSender:
        def __init__(self, port, fp):
            pass

        def start(self):
            return "Refuse(busy)"

        def stop(self):
            return 0, 0.0

    server = FakeServer()
    monkeypatch.setattr(flood, "start_server", lambda out, *flags: server)
    monkeypatch.setattr(flood, "fingerprint", lambda: bytes(32))
    monkeypatch.setattr(flood, "PacedSender", RefusedSender)
    monkeypatch.setattr(flood.time, "sleep", lambda s: None)
    assert flood.run_session_burst(tmp_path) == {"error": "the paced session was not accepted: Refuse(busy)"}
    assert flood.run_beside_flat_out(tmp_path)["error"].endswith("Refuse(busy)")
    assert server.stopped == 2
