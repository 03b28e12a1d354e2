"""The render engine: frames drawn at once, written on its writer thread in order, one session's
failing output ending that session only."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from protocol.frame import decode_frame
from synthesizer.engine import RenderEngine
from synthesizer.session_outputs import OutputSpec, SessionFailed
from synthesizer.pipeline import FrameRenderer
from synthesizer.renderer import _gl_call
from synthesizer.writer import SinkWriter

from synth_helpers import frames, video_frame_count


class _FailingSink:
    """Fails on frame ``at`` as a full disk would."""

    def __init__(self, at: int):
        self.at = at

    def write(self, index, frame, rendered):
        if index == self.at:
            raise OSError(28, "No space left on device")

    def close(self):
        pass


@pytest.fixture
def engine():
    e = RenderEngine(160, 120)
    yield e
    e.release()


def test_frames_are_written_in_order_on_the_writer_thread_with_what_was_drawn(engine, tmp_path):
    stream = [decode_frame(raw) for raw in frames(6)]
    written, threads = {"a": [], "b": []}, set()

    def on_written(sid):
        def done(rendered, error):
            threads.add(threading.current_thread().name)
            written[sid].append((rendered.image, error))
        return done

    for sid in written:
        engine.open(sid, OutputSpec(tmp_path / f"{sid}.mp4", 30.0, csv=tmp_path / f"{sid}.csv"))
    drawn = [engine.render(sid, i, f, on_written(sid)) for i, f in enumerate(stream) for sid in written]
    stats = {sid: engine.close(sid) for sid in written}
    assert all(s["frames"] == 6 and s["failure"] is None for s in stats.values())
    assert threads == {"sink-writer"}
    assert [error for _, error in written["a"]] == [None] * 6
    assert all(img is d.image for (img, _), d in zip(written["a"], drawn[0::2]))  # the frame drawn, not a later one
    assert video_frame_count(tmp_path / "a.mp4") == 6 and video_frame_count(tmp_path / "b.mp4") == 6
    reference = FrameRenderer(160, 120, channel_order="bgr")
    try:
        expected = reference.render(stream[3].probabilities, stream[3].yaw, stream[3].pitch, stream[3].roll)
    finally:
        reference.close()
    assert np.array_equal(written["b"][3][0], expected)


def test_a_failing_output_ends_its_session_only(engine, tmp_path):
    stream = [decode_frame(raw) for raw in frames(6)]
    errors = {"full": [], "fine": []}
    for sid in errors:
        engine.open(sid, OutputSpec(tmp_path / f"{sid}.mp4", 30.0))
    engine.sessions["full"].sinks.insert(0, _FailingSink(at=2))  # before the video: it never sees frame 2
    refused = None
    for i, f in enumerate(stream):
        engine.render("fine", i, f, lambda r, e: errors["fine"].append(e))
        try:
            engine.render("full", i, f, lambda r, e: errors["full"].append(e))
        except SessionFailed as exc:
            refused = str(exc)
    stats = {sid: engine.close(sid) for sid in errors}
    assert errors["fine"] == [None] * 6 and stats["fine"]["frames"] == 6
    assert errors["full"][:2] == [None, None] and "No space left" in errors["full"][2]
    assert set(errors["full"][2:]) == {errors["full"][2]}  # frames drawn after it are refused with its reason
    assert refused is not None and "No space left" in refused  # ... and once it is known, not drawn at all
    assert stats["full"]["frames"] == 2 and "No space left" in stats["full"]["failure"]
    assert video_frame_count(tmp_path / "full.mp4") == 2  # closed at the failure: playable to its last frame


def test_the_writer_runs_jobs_in_order_and_survives_a_failing_one():
    writer = SinkWriter(depth=2)
    ran = []

    def boom():
        raise RuntimeError("a bug in a sink")

    try:
        for job in (lambda: ran.append(1), boom, lambda: ran.append(2), lambda: ran.append(3)):
            writer.put(job)
        writer.drain()
        assert ran == [1, 2, 3]
    finally:
        writer.close()
    with pytest.raises(RuntimeError):
        writer.put(lambda: None)


def test_the_rasterizer_is_waited_for_without_the_gil():
    assert _gl_call("glFinish") is not None  # glFinish through ctypes: the writer thread runs meanwhile
    assert _gl_call("glFlush") is not None  # a frame's drawing starts at once, the caller poses the next


def test_a_warmed_up_engine_draws_and_times_its_sessions_as_a_cold_one(tmp_path):
    stream = [decode_frame(raw) for raw in frames(3)]
    results = {}
    for warm in (False, True):
        e = RenderEngine(160, 120)
        try:
            if warm:
                e.warm_up()
            e.open("s", OutputSpec(tmp_path / f"{warm}.mp4", 30.0))
            images = [e.render("s", i, f).image for i, f in enumerate(stream)]
            results[warm] = (images, e.close("s"))
        finally:
            e.release()
    (cold, cold_stats), (warmed, warm_stats) = results[False], results[True]
    assert all(np.array_equal(a, b) for a, b in zip(cold, warmed))
    assert warm_stats["frames"] == 3 and warm_stats["count"] == cold_stats["count"]  # the warm-up is no session's


def test_a_submitted_frame_is_read_back_when_the_next_is_posed_or_at_flush(engine, tmp_path):
    stream = [decode_frame(raw) for raw in frames(4)]
    written = []
    for sid in ("a", "b"):
        engine.open(sid, OutputSpec(tmp_path / f"{sid}.mp4", 30.0))
    engine.submit("a", 0, stream[0], lambda r, e: written.append(("a", 0, e)))
    engine.writer.drain()
    assert written == []  # in flight: drawing while the caller would pose the next
    engine.submit("b", 0, stream[1], lambda r, e: written.append(("b", 0, e)))
    engine.writer.drain()
    assert written == [("a", 0, None)]  # read back once the next frame (another session's) was posed
    assert engine.flush() is not None and engine.flush() is None  # the last one, then none in flight
    engine.writer.drain()
    assert written == [("a", 0, None), ("b", 0, None)]
    engine.submit("a", 1, stream[2], lambda r, e: written.append(("a", 1, e)))
    stats = engine.close("a")  # closing reads back what is in flight first
    assert stats["frames"] == 2 and written[-1] == ("a", 1, None)
    assert video_frame_count(tmp_path / "a.mp4") == 2


def test_a_frame_that_cannot_be_read_back_ends_its_session_only(engine, tmp_path, monkeypatch):
    stream = [decode_frame(raw) for raw in frames(4)]
    heard = {"bad": [], "fine": []}
    for sid in heard:
        engine.open(sid, OutputSpec(tmp_path / f"{sid}.mp4", 30.0))
    finish, reads = engine.renderer.finish, []

    def failing_finish(posed):
        rendered = finish(posed)
        reads.append(posed)
        if len(reads) == 4:  # read back in the order handed in: fine 0, bad 0, fine 1, bad 1
            raise RuntimeError("GL_OUT_OF_MEMORY")
        return rendered

    monkeypatch.setattr(engine.renderer, "finish", failing_finish)
    refused = []
    for i, f in enumerate(stream):
        for sid in ("fine", "bad"):
            try:
                engine.submit(sid, i, f, lambda r, e, sid=sid: heard[sid].append((r is not None, e)))
            except SessionFailed as exc:
                refused.append((sid, i, str(exc)))
    stats = {sid: engine.close(sid) for sid in heard}
    assert heard["fine"] == [(True, None)] * 4 and stats["fine"]["frames"] == 4
    assert heard["bad"][0] == (True, None) and heard["bad"][1][0] is False  # its second frame: no image, why
    assert "GL_OUT_OF_MEMORY" in heard["bad"][1][1] and stats["bad"]["frames"] == 1
    assert [(sid, i) for sid, i, _ in refused] == [("bad", 2), ("bad", 3)]  # later frames refused, not drawn
    assert video_frame_count(tmp_path / "bad.mp4") == 1 and video_frame_count(tmp_path / "fine.mp4") == 4


def test_a_frame_that_cannot_be_posed_ends_its_session_and_the_frame_in_flight_is_kept(engine, tmp_path,
                                                                                        monkeypatch):
    stream = [decode_frame(raw) for raw in frames(2)]
    heard = []
    for sid in ("fine", "bad"):
        engine.open(sid, OutputSpec(tmp_path / f"{sid}.mp4", 30.0))
    engine.submit("fine", 0, stream[0], lambda r, e: heard.append(("fine", e)))
    pose = engine.renderer.pose_frame
    monkeypatch.setattr(engine.renderer, "pose_frame",
                        lambda f: (_ for _ in ()).throw(ValueError("no such FAP")) if f is stream[1] else pose(f))
    with pytest.raises(SessionFailed, match="no such FAP"):
        engine.submit("bad", 0, stream[1])
    engine.writer.drain()
    assert heard == [("fine", None)]  # the other session's frame in flight was read back and written
    assert engine.close("fine")["frames"] == 1 and "no such FAP" in engine.close("bad")["failure"]


def test_a_worker_answers_a_lone_frame_without_waiting_for_the_next(tmp_path):
    """The worker reads its frame in flight back as soon as nothing else is queued: a paced session's
    frame is not held back until its next one arrives."""
    import queue

    from synthesizer.worker import serve

    inbox, answers = queue.Queue(), queue.Queue()
    worker = threading.Thread(target=serve, args=(inbox.get, answers.put, (160, 120)), daemon=True)
    worker.start()
    try:
        assert answers.get(timeout=60) == ("ready", None)
        inbox.put(("open", "s", OutputSpec(tmp_path / "s.mp4", 30.0)))
        assert answers.get(timeout=30) == ("opened", "s", None)
        inbox.put(("frame", "s", 0, decode_frame(frames(1)[0])))
        assert answers.get(timeout=30) == ("done", "s", 0, None, None)  # nothing more was sent meanwhile
        inbox.put(("close", "s"))
        assert answers.get(timeout=30)[:2] == ("closed", "s")
    finally:
        inbox.put(("stop",))
        worker.join(30)
    assert video_frame_count(tmp_path / "s.mp4") == 1
