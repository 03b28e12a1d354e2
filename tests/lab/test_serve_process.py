"""`lab.serve_process.ServeProcess`: the real ``synthesizer serve`` the benches and probes start as a
child, its figures read from /proc, and nothing of it left running after its stop."""

import signal

from protocol.frame import encode_frame
from protocol.reply import Accept

from lab.serve_process import ServeProcess, processes_in_group
from lab.session_client import open_session, send_paced


def test_a_served_session_is_rendered_counted_and_the_group_is_gone_after_stop(tmp_path):
    from synthesizer.default_model import default_fingerprint

    server = ServeProcess.start(tmp_path, "--render-workers", "1", size="96x72")
    try:
        assert server.proc.pid in server.group() and len(server.group()) >= 2  # the server and its render worker
        assert server.memory_mib() > 20 and server.open_fds() > 3  # a Python process with a GL context
        sock, reply = open_session(server.port, default_fingerprint(), "probe")
        assert reply == Accept()
        frames = [encode_frame([1 / 6] * 6, yaw=k, pitch=0.0, roll=0.0) for k in range(5)]
        assert send_paced(sock, frames, 5, fps=30.0) == 5
        sock.close()
    finally:
        code = server.stop(signal.SIGINT)
    assert code == 0
    assert processes_in_group(server.proc.pid) == []
    assert server.rendered("probe") == 5  # rows of its FAP CSV
    assert server.session_stats("probe")["frames"] == 5
    assert server.stats()["sessions"][0]["session"].endswith("-probe")
    assert "error" not in server.log.read_text().lower()


def test_a_server_that_cannot_start_is_said_with_its_log(tmp_path):
    try:
        ServeProcess.start(tmp_path, "--size", "not-a-size", timeout=60)
    except RuntimeError as exc:
        assert "did not start" in str(exc) and str(tmp_path / "server.log") in str(exc)
    else:
        raise AssertionError("a server with a bad flag started")
