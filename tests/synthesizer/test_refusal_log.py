"""Refusals in the log: the first of a kind from an address at once, the rest counted, never lost."""

import logging

from synthesizer.refusal_log import RefusalLog


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def _lines(caplog):
    return [r.getMessage() for r in caplog.records]


def test_a_flood_from_one_address_is_one_line_a_second_with_its_count(caplog):
    clock = Clock()
    refusals = RefusalLog(logging.getLogger("test.refusals"), interval=1.0, clock=clock)
    with caplog.at_level(logging.WARNING, "test.refusals"):
        written = []
        for _ in range(500):  # 500 refusals in half a second
            written.append(refusals.log(logging.WARNING, ("10.0.0.9", "pending"), "%s: too many", "10.0.0.9"))
            clock.now += 0.001
        clock.now += 0.6
        refusals.log(logging.WARNING, ("10.0.0.9", "pending"), "%s: too many", "10.0.0.9")
    assert written[0] and not any(written[1:])
    assert _lines(caplog) == ["10.0.0.9: too many",
                              "10.0.0.9: too many (and 499 more like it in the 1 s before, not logged one by one)"]


def test_other_addresses_and_kinds_are_logged_at_once(caplog):
    refusals = RefusalLog(logging.getLogger("test.refusals"), interval=1.0, clock=Clock())
    with caplog.at_level(logging.WARNING, "test.refusals"):
        for key in (("a", "pending"), ("b", "pending"), ("a", "bad header"), ("a", "pending")):
            refusals.log(logging.WARNING, key, "%s %s", *key)
    assert _lines(caplog) == ["a pending", "b pending", "a bad header"]  # the second "a pending" is counted


def test_what_is_held_back_is_reported_when_the_server_closes(caplog):
    refusals = RefusalLog(logging.getLogger("test.refusals"), interval=1.0, clock=Clock())
    with caplog.at_level(logging.WARNING, "test.refusals"):
        for _ in range(3):
            refusals.log(logging.WARNING, ("10.0.0.9", "pending"), "refused")
        refusals.flush()
        refusals.flush()  # nothing twice
    assert _lines(caplog) == ["refused", "10.0.0.9: 2 more refusals like the last one logged, not logged one by one"]


def test_interval_zero_logs_every_line(caplog):
    refusals = RefusalLog(logging.getLogger("test.refusals"), interval=0.0, clock=Clock())
    with caplog.at_level(logging.WARNING, "test.refusals"):
        for _ in range(3):
            refusals.log(logging.WARNING, ("a", 1), "refused")
    assert _lines(caplog) == ["refused"] * 3
