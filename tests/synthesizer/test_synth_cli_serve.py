"""``python -m synthesizer serve`` as a process: bind, sessions, SIGTERM, summary, stats JSON."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import threading

import pytest

from protocol.asset_dir import PROJECT_ROOT
from synth_helpers import frames, open_session, video_frame_count, wait_for



@pytest.mark.parametrize("loop", ["uvloop", "asyncio"])
def test_serve_renders_a_session_and_shuts_down_cleanly_on_sigterm(tmp_path, fingerprint, loop):
    if loop == "uvloop":
        pytest.importorskip("uvloop")
    stats_path = tmp_path / "stats.json"
    proc = subprocess.Popen([sys.executable, "-m", "synthesizer", "serve", "--listen", "127.0.0.1:0",
                             "--out", str(tmp_path / "out"), "--size", "160x120", "--stats-json", str(stats_path),
                             "--event-loop", loop],
                            cwd=PROJECT_ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        match = re.search(r"listening on 127\.0\.0\.1:(\d+)", line)
        assert match, line
        sock, reply = open_session(int(match.group(1)), fingerprint, name="cli")
        sock.sendall(b"".join(frames(5)))
        sock.close()
        # wait for the session's end in the log, then ask the server to stop
        errors: list[str] = []
        ended = threading.Event()

        def watch():
            for err_line in proc.stderr:
                errors.append(err_line)
                if "ended after" in err_line:
                    ended.set()

        threading.Thread(target=watch, daemon=True).start()
        assert ended.wait(60), "".join(errors)
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0
    assert "5 frames" in out and "fps rendering" in out
    stats = json.loads(stats_path.read_text())
    assert stats["frames"] == 5 and stats["fps"] > 0 and set(stats["stage_ms"]) >= {"decode", "bn", "render"}
    mp4 = next((tmp_path / "out").glob("*-cli.mp4"))
    assert video_frame_count(mp4) == 5


def test_serve_reports_a_taken_port_in_one_line(tmp_path):
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        done = subprocess.run([sys.executable, "-m", "synthesizer", "serve", "--listen", f"127.0.0.1:{port}",
                               "--out", str(tmp_path)], cwd=PROJECT_ROOT, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert "cannot listen" in done.stderr and "Traceback" not in done.stderr


def test_ctrl_c_closes_a_live_session_with_a_playable_video(tmp_path, fingerprint):
    import os
    log_path = tmp_path / "serve.log"
    with open(log_path, "w") as log:
        proc = subprocess.Popen([sys.executable, "-m", "synthesizer", "serve", "--listen", "127.0.0.1:0",
                                 "--out", str(tmp_path / "out"), "--size", "160x120"],
                                cwd=PROJECT_ROOT, stdout=subprocess.PIPE, stderr=log, text=True,
                                start_new_session=True)  # its own process group, as a terminal's job
    sock = None
    try:
        match = re.search(r"listening on 127\.0\.0\.1:(\d+)", proc.stdout.readline())
        assert match
        sock, reply = open_session(int(match.group(1)), fingerprint, name="live")
        sock.sendall(b"".join(frames(6)))
        out_dir = tmp_path / "out"
        assert wait_for(lambda: [sum(1 for _ in open(p)) for p in out_dir.glob("*.faps.csv")] == [7], 60)
        os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C: the server and its render processes all get it
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
        if sock is not None:
            sock.close()
    assert proc.returncode == 0, log_path.read_text()
    assert "server shut down" in out, out + log_path.read_text()
    assert video_frame_count(next((tmp_path / "out").glob("*-live.mp4"))) == 6


@pytest.mark.parametrize("flags, needle", [
    (["--idle-timeout", "-1"], "--idle-timeout"),
    (["--idle-timeout", "0"], "--idle-timeout"),
    (["--idle-timeout", "nan"], "--idle-timeout"),
    (["--handshake-timeout", "inf"], "--handshake-timeout"),
    (["--max-sessions", "0"], "--max-sessions"),
    (["--max-sessions", "-4"], "--max-sessions"),
    (["--preview", "70000"], "--preview"),
    (["--size", "0x480"], "--size"),
    (["--listen", "127.0.0.1:65536"], "--listen"),
])
def test_serve_refuses_nonsense_settings_in_one_line_before_starting(tmp_path, capsys, flags, needle):
    from synthesizer.__main__ import main
    with pytest.raises(SystemExit) as exit_info:
        main(["serve", "--out", str(tmp_path), *flags])
    assert exit_info.value.code == 2
    errors = [line for line in capsys.readouterr().err.splitlines() if "error:" in line]
    assert len(errors) == 1 and needle in errors[0] and repr(flags[1]) in errors[0]


def test_a_nonsense_environment_default_is_refused_like_a_flag(tmp_path, capsys, monkeypatch):
    from synthesizer.__main__ import main
    monkeypatch.setenv("NINEBYTE_IDLE_TIMEOUT", "-1")
    with pytest.raises(SystemExit):
        main(["serve", "--out", str(tmp_path)])
    assert "--idle-timeout" in capsys.readouterr().err


@pytest.mark.parametrize("how", ["flag", "environment"])
def test_an_unknown_event_loop_is_one_line_and_exit_2(tmp_path, how):
    import os
    argv = [sys.executable, "-m", "synthesizer", "serve", "--listen", "127.0.0.1:0", "--out", str(tmp_path)]
    env = dict(os.environ)
    if how == "flag":
        argv += ["--event-loop", "tokio"]
    else:
        env["NINEBYTE_EVENT_LOOP"] = "tokio"
    done = subprocess.run(argv, cwd=PROJECT_ROOT, env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert done.stderr.strip().splitlines()[-1].endswith("unknown event loop 'tokio'; choose from uvloop, asyncio")
    assert "Traceback" not in done.stderr
