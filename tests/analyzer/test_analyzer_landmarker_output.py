"""The landmarker's result read from its C struct is the public result, exactly, and the public
path still works where mediapipe's ctypes layer is not the expected one."""

import cv2
import numpy as np
import pytest

from analyzer.landmarker_output import CResultReader, from_result
from analyzer.tracker import FaceTracker
from analyzer_helpers import asset


@pytest.fixture(scope="module")
def photo():
    return cv2.imread(str(asset("single_face.jpg")))


@pytest.mark.parametrize("blendshapes, transform", [(False, False), (True, True)])
def test_the_c_struct_gives_the_public_results_numbers(photo, blendshapes, transform):
    # IMAGE mode: each call is independent of the previous one, so the two reads are of one result.
    with FaceTracker(video=False, blendshapes=blendshapes, transform=transform) as tracker:
        reader = CResultReader.of(tracker.landmarker, video=False)
        assert reader is not None  # the pinned mediapipe has the layer this reads
        prepared = tracker.prepare(photo)
        direct = reader(prepared.image)
        public = from_result(tracker.landmarker.detect(prepared.image))
    assert direct.normalized.shape == (478, 3) and direct.normalized.dtype == np.float64
    np.testing.assert_array_equal(direct.normalized, public.normalized)
    for got, want in ((direct.blendshapes, public.blendshapes), (direct.transform, public.transform)):
        if blendshapes:
            np.testing.assert_array_equal(got, want)
        else:
            assert got is None and want is None


def test_no_face_is_none_on_both_paths():
    blank = np.full((240, 320, 3), 128, np.uint8)
    with FaceTracker(video=False, blendshapes=False, transform=False) as tracker:
        prepared = tracker.prepare(blank)
        assert CResultReader.of(tracker.landmarker, video=False)(prepared.image) is None
        assert from_result(tracker.landmarker.detect(prepared.image)) is None


def test_a_video_tracker_reads_the_same_face_without_the_c_reader(photo):
    # The fallback: a tracker whose mediapipe lacks the layer reads the public result instead.
    with FaceTracker(video=True, blendshapes=True, transform=False) as fast, \
            FaceTracker(video=True, blendshapes=True, transform=False) as public:
        public._reader = None
        a = fast.detect(fast.prepare(photo), 0.0)
        b = public.detect(public.prepare(photo), 0.0)
    np.testing.assert_array_equal(a.pixels, b.pixels)
    np.testing.assert_array_equal(a.blendshapes, b.blendshapes)


def test_a_landmarker_without_the_ctypes_layer_gets_no_reader():
    class Public:  # what another mediapipe's landmarker might look like: no _lib, no _handle
        pass

    assert CResultReader.of(Public(), video=True) is None


def test_a_closed_landmarker_is_refused_not_called(photo):
    # close() frees the native landmarker: a call after it must raise, never use the freed handle.
    tracker = FaceTracker(video=False, blendshapes=False, transform=False)
    prepared = tracker.prepare(photo)
    reader = CResultReader.of(tracker.landmarker, video=False)
    tracker.close()
    with pytest.raises(RuntimeError, match="closed"):
        tracker.landmark(prepared)
    with pytest.raises(RuntimeError, match="closed"):
        reader(prepared.image)


def test_the_reader_calls_the_landmarker_from_the_callers_thread(photo):
    # MediaPipe's wrapper hands each call to its one-thread executor; the reader makes the call
    # itself (two thread hand-overs less a frame): with that executor kept busy, a frame still reads.
    import threading

    with FaceTracker(video=True, blendshapes=False, transform=False) as tracker:
        prepared = tracker.prepare(photo)
        want = tracker.landmark(prepared, 0.0)
        gate, got = threading.Event(), []
        busy = tracker.landmarker._lib._executor.submit(gate.wait, 30.0)
        caller = threading.Thread(target=lambda: got.append(tracker.landmark(prepared, 1 / 30)))
        try:
            caller.start()
            caller.join(timeout=10.0)
            assert got, "the call waited for MediaPipe's executor"
        finally:
            gate.set()
            busy.result()
            caller.join()
    np.testing.assert_allclose(got[0].normalized, want.normalized, atol=0.02)  # the next frame of a still


def test_calls_from_several_threads_are_serialised(photo):
    # IMAGE mode: every call is independent, so each thread must get the single-thread answer.
    from concurrent.futures import ThreadPoolExecutor

    with FaceTracker(video=False, blendshapes=True, transform=False) as tracker:
        prepared = tracker.prepare(photo)
        want = tracker.landmark(prepared)
        with ThreadPoolExecutor(4) as pool:
            outputs = list(pool.map(lambda _: tracker.landmark(prepared), range(24)))
    for got in outputs:
        np.testing.assert_array_equal(got.normalized, want.normalized)
        np.testing.assert_array_equal(got.blendshapes, want.blendshapes)


def test_a_failing_call_raises_as_mediapipe_raises(photo):
    # VIDEO mode refuses a timestamp that does not increase: the C status becomes MediaPipe's exception.
    with FaceTracker(video=True, blendshapes=False, transform=False) as tracker:
        reader = CResultReader.of(tracker.landmarker, video=True)
        prepared = tracker.prepare(photo)
        reader(prepared.image, 5)
        with pytest.raises(ValueError, match="timestamp"):
            reader(prepared.image, 5)
        assert reader(prepared.image, 6) is not None  # and the landmarker goes on
