"""Fuzzing the decoders: crashes, hangs and chunking disagreements.

Every case is a byte string built from a seeded generator (random bytes; a valid stream
with optional fields, residual layers and tokens, then mutated; truncations).  Each is
decoded all at once, in random chunks, and (every tenth case) one byte at a time.  A crash
is any exception other than `RemoteProtocolError`; a hang is a decoder that yields more
events than bytes; a chunking disagreement is a case whose events or verdict differ
between two splittings of the same bytes (h11's rule: a parser's verdict depends on the
bytes only).
"""

from __future__ import annotations

import random
import struct
import time
from dataclasses import dataclass, field

from protocol.decoder import NEED_DATA, ReplyDecoder, StreamDecoder
from protocol.errors import RemoteProtocolError
from protocol.frame import encode_frame
from protocol.header import SessionHeader
from protocol.reply import Accept, Reject, RejectCode

_FIELD_TYPES = (1, 2, 3, 4, 5, 6, 99, 200)


@dataclass
class FuzzResult:
    cases: int = 0
    bytes_fed: int = 0
    crashes: int = 0
    hangs: int = 0
    disagreements: int = 0
    rejected: int = 0  # cases that ended in a RemoteProtocolError (the expected verdict for most)
    seconds: float = 0.0
    examples: list[str] = field(default_factory=list)  # hex of the first failing cases

    def note(self, kind: str, data: bytes, detail: str) -> None:
        if len(self.examples) < 5:
            self.examples.append(f"{kind}: {detail}: {data[:64].hex()}")


def decode(data: bytes, chunks: list[int], decoder_type=StreamDecoder):
    """(events, error) after feeding ``data`` cut at ``chunks`` (sorted offsets)."""
    decoder = decoder_type()
    events: list = []
    bounds = [0, *chunks, len(data)]
    try:
        for a, b in zip(bounds, bounds[1:]):
            if b > a:
                decoder.receive_data(data[a:b])
                while (event := decoder.next_event()) is not NEED_DATA:
                    events.append(event)
                    if len(events) > len(data) + 2:
                        raise _Hang
        decoder.receive_data(b"")
        events.append(decoder.next_event())
        return events, None
    except RemoteProtocolError as exc:
        return events, exc


class _Hang(Exception):
    pass


def _tlv_block(rng: random.Random) -> bytes:
    out = b""
    for _ in range(rng.randint(0, 5)):
        kind = rng.choice(_FIELD_TYPES)
        value = rng.randbytes(rng.randint(0, 12))
        length = max(0, len(value) + rng.choice((0, 0, 0, -2, -1, 1, 3, 40)))
        out += bytes([kind]) + struct.pack("<H", length) + value
    return out


def _valid_stream(rng: random.Random) -> bytes:
    """A header (optional fields of every kind, sometimes the residual layer) and frames."""
    kwargs = dict(fps=rng.choice((25, 29.97, 30, 60)), model_fingerprint=rng.randbytes(32))
    if rng.random() < 0.5:
        kwargs["session_name"] = "".join(rng.choice("abcé-_/.. ") for _ in range(rng.randint(0, 20)))
    if rng.random() < 0.3:
        kwargs["frame_size"] = (rng.randint(1, 4000), rng.randint(1, 4000))
    if rng.random() < 0.3:
        kwargs["token"] = "".join(rng.choice("abcdef0123456789-_") for _ in range(rng.randint(16, 40)))
    extra = 0
    if rng.random() < 0.3:
        header = SessionHeader.with_residual(1, 7, **kwargs)
        extra = 7
    else:
        header = SessionHeader(**kwargs)
    frames = b""
    for _ in range(rng.randint(0, 30)):
        p = [rng.random() for _ in range(6)]
        frames += encode_frame(p, rng.uniform(-90, 90), rng.uniform(-90, 90), rng.uniform(-90, 90))
        frames += rng.randbytes(extra)
    return header.encode() + frames


def make_case(rng: random.Random) -> tuple[bytes, type]:
    """One fuzz case and the decoder it is for."""
    kind = rng.random()
    if kind < 0.1:
        return rng.randbytes(rng.randint(0, 400)), StreamDecoder
    if kind < 0.2:
        block = _tlv_block(rng)
        head = b"9BYT" + bytes([1, 0]) + struct.pack("<H", rng.choice((0, 1, 3000))) + rng.randbytes(32)
        return head + struct.pack("<H", max(0, len(block) + rng.choice((0, 0, -1, 1)))) + block + rng.randbytes(
            rng.randint(0, 60)), StreamDecoder
    if kind < 0.25:
        reply = rng.choice([Accept(), Reject(RejectCode.BUSY, "full"), Reject(7, "no token")]).encode()
        data = bytearray(reply + rng.randbytes(rng.randint(0, 4)))
        for _ in range(rng.randint(0, 3)):
            data[rng.randrange(len(data))] = rng.randrange(256)
        return bytes(data), ReplyDecoder
    data = bytearray(_valid_stream(rng))
    for _ in range(rng.choice((0, 1, 1, 2, 3, 6))):
        data[rng.randrange(len(data))] = rng.randrange(256)
    if rng.random() < 0.3:
        data = data[:rng.randint(0, len(data))]
    return bytes(data), StreamDecoder


def run_fuzz(cases: int, seed: int = 12) -> FuzzResult:
    rng = random.Random(seed)
    result = FuzzResult()
    t0 = time.perf_counter()
    for i in range(cases):
        data, decoder_type = make_case(rng)
        result.cases += 1
        result.bytes_fed += len(data)
        splits = [[], sorted(rng.sample(range(len(data) + 1), min(len(data) + 1, rng.randint(1, 12))))]
        if i % 10 == 0:
            splits.append(list(range(1, len(data))))
        try:
            outcomes = [decode(data, cuts, decoder_type) for cuts in splits]
        except _Hang:
            result.hangs += 1
            result.note("hang", data, "more events than bytes")
            continue
        except Exception as exc:  # a crash: the decoder raised something it must not
            result.crashes += 1
            result.note("crash", data, repr(exc))
            continue
        if any(o != outcomes[0] for o in outcomes[1:]):
            result.disagreements += 1
            result.note("disagreement", data, "verdict depends on the chunking")
        if outcomes[0][1] is not None:
            result.rejected += 1
    result.seconds = time.perf_counter() - t0
    return result
