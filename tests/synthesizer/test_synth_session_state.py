"""The session's state table: the only transitions allowed, and the first ending wins."""

from __future__ import annotations

import pytest

from synthesizer.session_state import TRANSITIONS, EndReason, SessionLifecycle, State, StateError


def test_an_accepted_session_goes_through_closing_to_done():
    life = SessionLifecycle()
    for state in (State.OPENING, State.STREAMING, State.DRAINING):
        life.advance(state)
    life.end(EndReason.SHUTDOWN)
    assert life.state is State.CLOSING and life.accepted
    life.advance(State.DONE)
    assert TRANSITIONS[State.DONE] == frozenset()


@pytest.mark.parametrize("start, target", [(State.HANDSHAKE, State.STREAMING), (State.REFUSED, State.OPENING),
                                           (State.STREAMING, State.DONE), (State.DONE, State.CLOSING)])
def test_a_transition_the_table_does_not_allow_raises(start, target):
    life = SessionLifecycle()
    life.state = start
    with pytest.raises(StateError, match=f"{start.name} to {target.name}"):
        life.advance(target)


def test_the_first_ending_wins_and_only_a_peer_close_is_ok():
    life = SessionLifecycle()
    life.advance(State.OPENING)
    life.advance(State.STREAMING)
    life.end(EndReason.MALFORMED, "probabilities sum to 300, not 255")
    life.end(EndReason.SHUTDOWN)
    assert life.ending.reason is EndReason.MALFORMED and not life.ending.ok
    assert str(life.ending) == "malformed stream: probabilities sum to 300, not 255"
    closed = SessionLifecycle()
    closed.advance(State.OPENING)
    closed.advance(State.STREAMING)
    closed.end(EndReason.PEER_CLOSED)
    assert closed.ending.ok and str(closed.ending) == "peer closed the stream"
