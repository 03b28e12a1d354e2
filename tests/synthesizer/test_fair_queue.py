"""The render worker's inbox: each session in order, the running sessions in turn, starts in the
spare time but never starved, stop and end last."""

import threading

from synthesizer.fair_queue import STOP, SessionQueue


class Clock:
    """A clock the test moves by hand."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def _drain(q: SessionQueue, n: int) -> list[tuple]:
    return [q.get() for _ in range(n)]


def _running(q: SessionQueue, *sids: str) -> None:
    """Each of ``sids`` opened and had its first frame handed out: it is running."""
    for sid in sids:
        q.put(("open", sid, None))
        q.put(("frame", sid, -1, None))
        assert _drain(q, 2) == [("open", sid, None), ("frame", sid, -1, None)]


def test_a_burst_does_not_hold_up_a_session_that_sends_after_it():
    q = SessionQueue()
    _running(q, "paced", "burst")
    for i in range(6):
        q.put(("frame", "burst", i, None))
    q.put(("close", "burst"))
    q.put(("frame", "paced", 0, None))  # arrives behind the whole burst
    got = _drain(q, 8)
    assert got.index(("frame", "paced", 0, None)) == 1  # after one of the burst's, not all seven
    burst = [m for m in got if m[1] == "burst"]
    assert burst == [("frame", "burst", i, None) for i in range(6)] + [("close", "burst")]


def test_sessions_that_start_wait_for_the_running_ones():
    clock = Clock()
    q = SessionQueue(patience=0.1, clock=clock)
    _running(q, "paced")
    for message in (("open", "new1", None), ("open", "new2", None), ("frame", "new1", 0, None),
                    ("frame", "new2", 0, None)):  # two callers start at once ...
        q.put(message)
        clock.now += 0.001
    q.put(("frame", "paced", 0, None))  # ... before the running session's next frame
    got = _drain(q, 5)
    assert got[0] == ("frame", "paced", 0, None)  # it does not wait for their starts
    assert got[1:] == [("open", "new1", None), ("open", "new2", None),  # the longest-waiting start first,
                       ("frame", "new1", 0, None), ("frame", "new2", 0, None)]  # each in its own order


def test_a_session_is_running_once_its_first_frame_is_handed_out():
    clock = Clock()
    q = SessionQueue(patience=0.1, clock=clock)
    _running(q, "paced")
    q.put(("open", "new", None))
    q.put(("frame", "new", 0, None))
    q.put(("frame", "new", 1, None))
    assert _drain(q, 2) == [("open", "new", None), ("frame", "new", 0, None)]  # the worker had time
    q.put(("frame", "paced", 0, None))
    assert _drain(q, 2) == [("frame", "new", 1, None), ("frame", "paced", 0, None)]  # now they take turns


def test_a_start_is_not_starved_by_busy_running_sessions():
    clock = Clock()
    q = SessionQueue(patience=0.1, clock=clock)
    _running(q, "a", "b")
    q.put(("open", "new", None))
    got = []
    for i in range(6):  # the running sessions always have something queued
        q.put(("frame", "a", i, None))
        q.put(("frame", "b", i, None))
        got.append(q.get())
        clock.now += 0.03
    got += _drain(q, 7)
    # it had waited 0.12 s at the fifth take and joined the round there, behind a and b (without
    # the patience it would come last, after all twelve frames) ...
    assert got.index(("open", "new", None)) == 6
    assert [m[1] for m in got[4:9]] == ["a", "b", "new", "a", "b"]  # ... in turn with them, not ahead of all


def test_a_closed_session_that_comes_back_starts_again():
    q = SessionQueue(clock=Clock())
    _running(q, "paced", "gone")
    q.put(("close", "gone"))
    assert q.get() == ("close", "gone")
    q.put(("open", "gone", None))  # the same id again (a new session)
    q.put(("frame", "paced", 0, None))
    assert _drain(q, 2) == [("frame", "paced", 0, None), ("open", "gone", None)]


def test_sessions_with_backlogs_take_turns_one_message_each():
    q = SessionQueue()
    _running(q, *"abc")
    for i in range(3):
        for sid in "abc":
            q.put(("frame", sid, i, None))
    q.put(("frame", "a", 3, None))
    got = _drain(q, 10)
    assert [m[1] for m in got] == list("abcabcabca")
    for sid in "abc":
        assert [m[2] for m in got if m[1] == sid] == sorted(m[2] for m in got if m[1] == sid)


def test_stop_comes_after_everything_queued_and_then_stays():
    q = SessionQueue()
    q.put(("frame", "a", 0, None))
    q.put(STOP)
    q.put(("close", "a"))  # already read when the stop was: still handed out first
    assert _drain(q, 4) == [("frame", "a", 0, None), ("close", "a"), STOP, STOP]


def test_the_end_of_input_hands_out_what_is_queued_then_none():
    q = SessionQueue()
    q.put(("frame", "a", 0, None))
    q.end()
    assert _drain(q, 3) == [("frame", "a", 0, None), None, None]


def test_get_waits_for_a_message_from_another_thread():
    q = SessionQueue()
    got = []
    reader = threading.Thread(target=lambda: got.append(q.get()))
    reader.start()
    reader.join(0.2)
    assert reader.is_alive() and not got  # nothing queued: it waits
    q.put(("open", "a", None))
    reader.join(5)
    assert got == [("open", "a", None)]


def test_has_message_says_whether_get_would_return_at_once():
    q = SessionQueue()
    assert not q.has_message()  # the worker reads back its frame in flight before it waits
    q.put(("frame", "a", 0, None))
    assert q.has_message()
    q.get()
    assert not q.has_message()
    q.end()
    assert q.has_message()  # get returns None at once
