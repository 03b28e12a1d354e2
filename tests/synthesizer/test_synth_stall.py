"""StallMeter on a fake clock: far below the declared rate is stalled; our own backpressure is not."""

from __future__ import annotations

from synthesizer.stall import StallMeter


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def _feed(meter, clock, fps, seconds):
    for _ in range(int(fps * seconds)):
        clock.t += 1 / fps
        meter.received()


def test_a_peer_at_its_rate_or_half_of_it_is_not_stalled_and_a_drip_is():
    clock = Clock()
    meter = StallMeter(30.0, window=5.0, clock=clock)
    _feed(meter, clock, 30, 6)
    _feed(meter, clock, 15, 6)  # a camera at half its rate: slow, not stalled
    assert not meter.stalled()
    _feed(meter, clock, 0.5, 4)  # then one frame every 2 s
    assert not meter.stalled()  # the window still holds the earlier frames
    _feed(meter, clock, 0.5, 4)
    assert meter.stalled()


def test_time_the_server_spent_not_reading_is_not_the_peers():
    clock = Clock()
    meter = StallMeter(30.0, window=2.0, clock=clock)
    _feed(meter, clock, 30, 3)
    clock.t += 10.0  # the renderer was behind: the server read nothing for 10 s
    meter.paused(10.0)
    assert not meter.stalled()
    clock.t += 2.5
    assert meter.stalled()


def test_a_rate_too_low_to_judge_is_left_to_the_idle_timeout():
    clock = Clock()
    meter = StallMeter(0.1, window=5.0, clock=clock)
    clock.t += 100
    assert not meter.enabled and not meter.stalled()


def test_the_wait_for_the_first_frame_is_not_a_stall_and_the_meter_runs_from_that_frame():
    clock = Clock()
    meter = StallMeter(30.0, window=5.0, clock=clock)  # made at Accept
    clock.t += 8.0  # the sender is still starting (an analyzer loading its landmarker): the idle timeout's
    assert not meter.stalled()
    _feed(meter, clock, 30, 1)  # then it streams at its rate ...
    clock.t += 4.0  # ... and pauses: not yet a whole window since its first frame
    assert not meter.stalled()
    clock.t += 1.5  # 5 s without the 15 frames the window needs
    assert meter.stalled()


def test_a_first_frame_held_back_does_not_buy_more_than_the_grace():
    """A drip that waits just under the idle timeout before its first frame is judged from
    START_GRACE after Accept, not from that frame."""
    clock = Clock()
    meter = StallMeter(30.0, window=5.0, clock=clock, start_grace=5.0)
    clock.t += 9.9
    meter.received()  # one frame, then nothing
    clock.t += 0.2
    assert meter.stalled()  # judged from 5 s after Accept (not from 9.9 s): one frame in the window


def test_a_peer_that_never_sends_a_frame_is_stalled_after_the_grace_and_a_window():
    clock = Clock()
    meter = StallMeter(30.0, window=5.0, clock=clock, start_grace=2.0)
    clock.t += 6.9
    assert not meter.stalled()
    clock.t += 0.2
    assert meter.stalled()
