"""The render worker's inbox: each session in order, the sessions in turn, stop and end last."""

import threading

from synthesizer.fair_queue import STOP, SessionQueue


def _drain(q: SessionQueue, n: int) -> list[tuple]:
    return [q.get() for _ in range(n)]


def test_a_burst_does_not_hold_up_a_session_that_sends_after_it():
    q = SessionQueue()
    q.put(("open", "burst", None))
    for i in range(6):
        q.put(("frame", "burst", i, None))
    q.put(("close", "burst"))
    q.put(("frame", "paced", 0, None))  # arrives behind the whole burst
    got = _drain(q, 9)
    assert got.index(("frame", "paced", 0, None)) == 1  # after one of the burst's, not all eight
    burst = [m for m in got if m[1] == "burst"]
    assert burst == [("open", "burst", None)] + [("frame", "burst", i, None) for i in range(6)] + [("close", "burst")]


def test_sessions_with_backlogs_take_turns_one_message_each():
    q = SessionQueue()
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
