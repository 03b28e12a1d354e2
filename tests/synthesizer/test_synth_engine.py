"""The render engine: frames drawn at once, written on its writer thread in order, one session's
failing output ending that session only."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from protocol.frame import decode_frame
from synthesizer.engine import OutputSpec, RenderEngine, SessionFailed
from synthesizer.pipeline import FrameRenderer
from synthesizer.renderer import _gl_finish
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
    assert _gl_finish() is not None  # glFinish through ctypes: the writer thread runs meanwhile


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
