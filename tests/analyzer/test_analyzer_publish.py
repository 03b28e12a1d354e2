"""--publish as users give it: bad values are one line before anything opens; with no broker the
analysis and the recording go to the end, then one line and exit 5 (the broker itself: tests/integration)."""

from analyzer_helpers import asset
from test_analyzer_cli import assert_one_line_error, run_cli


def test_a_value_that_is_not_a_broker_url():
    assert_one_line_error(run_cli(str(asset("single_face.mp4")), "--publish", "broker:4222", "--max-frames", "1"),
                          "--publish", "nats://HOST:PORT")


def test_connect_and_publish_together_are_refused():
    proc = run_cli(str(asset("single_face.mp4")), "--publish", "nats://127.0.0.1:1", "--connect", "127.0.0.1:1")
    assert_one_line_error(proc, "--connect and --publish")
    assert proc.returncode == 2


def test_no_broker_streams_nothing_but_analyses_and_records_everything(tmp_path):
    from protocol.recording import read_recording

    proc = run_cli(str(asset("single_face.mp4")), "--publish", "nats://127.0.0.1:1", "--wait-connect", "1",
                   "--max-frames", "5", "--record", str(tmp_path / "r.nb"), "--quiet")
    assert_one_line_error(proc, "no synthesizer took the session through the broker at nats://127.0.0.1:1")
    assert proc.returncode == 5
    assert "frames=5" in proc.stdout and "sent=0" in proc.stdout
    assert len(read_recording(tmp_path / "r.nb").frames) == 5
