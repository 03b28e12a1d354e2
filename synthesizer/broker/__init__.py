"""Sessions through a NATS broker (``serve --nats nats://HOST:PORT``): a thin adapter, as
websockets' asyncio/ is to its sans-IO core.

The broker side only turns a session's subject into a byte stream and its announcement's reply
into a writer (`link`), claims sessions from the synthesizers' queue group (`intake`) and tells
viewers which sessions are live (`live`).  Everything else — the decoder, `judge_header`, the
render workers, the outputs, the session's states — is the server's own session machinery
(`synthesizer.session`), unchanged.  The subjects and messages are `protocol.broker`'s.
"""

from .intake import BrokerIntake, BrokerRefused
from .live import LiveDirectory

__all__ = ["BrokerIntake", "BrokerRefused", "LiveDirectory"]
