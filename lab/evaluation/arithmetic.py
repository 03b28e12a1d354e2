"""An adaptive binary arithmetic coder (integer, 32-bit state) with adaptive frequency models.

This is the entropy coder of the MPEG-4 FAP baselines (ISO/IEC 14496-2 codes FAP
prediction residuals "using an adaptive arithmetic coder").  It is hand-written on
purpose: PyPI has no maintained pure-Python adaptive arithmetic coder
(`arithmetic-compressor` 0.2 and `arcode` 0.1 are unmaintained; `constriction` is
maintained but compiled, brings no adaptive model and would need a per-symbol model
rebuild across the Python boundary), and the baseline's byte counts are the point of
the comparison, so the coder must be one we can read and test end to end.

The algorithm is the classic Witten-Neal-Cleary integer coder ("bit plus follow"):
the interval [low, high] lives in 32 bits, is renormalised bit by bit, and the
encoder defers bits while the interval straddles the midpoint.  A model's total
count stays <= 2**16 so every symbol keeps a non-empty sub-interval.

Sans-IO: the encoder returns bytes, the decoder takes bytes.
"""

from __future__ import annotations

from bisect import bisect_right
from itertools import accumulate

STATE_BITS = 32
_FULL = 1 << STATE_BITS
_MASK = _FULL - 1
_HALF = 1 << (STATE_BITS - 1)
_QUARTER = 1 << (STATE_BITS - 2)
MAX_TOTAL = 1 << 16  # well under _QUARTER: each symbol keeps a non-empty sub-interval


class AdaptiveModel:
    """Frequency counts over symbols 0..n-1 that follow the data.

    Every symbol starts at count 1; coding a symbol adds `increment` to it; when the
    total passes `limit` all counts are halved (kept >= 1), so the model forgets old
    statistics - the usual adaptive arithmetic-coding model.
    """

    def __init__(self, n_symbols: int, increment: int = 32, limit: int = 1 << 13) -> None:
        if not 1 <= n_symbols <= limit <= MAX_TOTAL:
            raise ValueError(f"need 1 <= n_symbols ({n_symbols}) <= limit ({limit}) <= {MAX_TOTAL}")
        self.n_symbols = n_symbols
        self.increment = increment
        self.limit = limit
        self.freqs = [1] * n_symbols
        self._cum: list[int] | None = None

    def _cumulative(self) -> list[int]:
        if self._cum is None:
            self._cum = [0, *accumulate(self.freqs)]
        return self._cum

    @property
    def total(self) -> int:
        return self._cumulative()[-1]

    def interval(self, symbol: int) -> tuple[int, int, int]:
        """(cum_low, cum_high, total) of `symbol`."""
        if not 0 <= symbol < self.n_symbols:
            raise ValueError(f"symbol {symbol} outside 0..{self.n_symbols - 1}")
        cum = self._cumulative()
        return cum[symbol], cum[symbol + 1], cum[-1]

    def symbol_for(self, target: int) -> int:
        """The symbol whose cumulative interval holds `target` (0 <= target < total)."""
        return bisect_right(self._cumulative(), target) - 1

    def update(self, symbol: int) -> None:
        self.freqs[symbol] += self.increment
        self._cum = None
        if sum(self.freqs) > self.limit:
            self.freqs = [max(1, f >> 1) for f in self.freqs]


class UniformModel:
    """Equal probability over 0..n-1, never adapts (raw values after an escape)."""

    def __init__(self, n_symbols: int) -> None:
        if not 1 <= n_symbols <= MAX_TOTAL:
            raise ValueError(f"n_symbols must be in 1..{MAX_TOTAL}")
        self.n_symbols = n_symbols
        self.total = n_symbols

    def interval(self, symbol: int) -> tuple[int, int, int]:
        if not 0 <= symbol < self.n_symbols:
            raise ValueError(f"symbol {symbol} outside 0..{self.n_symbols - 1}")
        return symbol, symbol + 1, self.n_symbols

    def symbol_for(self, target: int) -> int:
        return target

    def update(self, symbol: int) -> None:
        pass


Model = AdaptiveModel | UniformModel


class ArithmeticEncoder:
    """Encode symbols under (adaptive) models; `finish()` returns the byte-aligned codeword."""

    def __init__(self) -> None:
        self._low = 0
        self._high = _MASK
        self._pending = 0
        self._bits: list[int] = []
        self._finished = False

    def _emit(self, bit: int) -> None:
        self._bits.append(bit)
        self._bits.extend([bit ^ 1] * self._pending)
        self._pending = 0

    def encode(self, model: Model, symbol: int) -> None:
        if self._finished:
            raise RuntimeError("encoder already finished")
        lo, hi, total = model.interval(symbol)
        span = self._high - self._low + 1
        self._high = self._low + span * hi // total - 1
        self._low = self._low + span * lo // total
        while True:
            if self._high < _HALF:
                self._emit(0)
            elif self._low >= _HALF:
                self._emit(1)
                self._low -= _HALF
                self._high -= _HALF
            elif self._low >= _QUARTER and self._high < _HALF + _QUARTER:
                self._pending += 1
                self._low -= _QUARTER
                self._high -= _QUARTER
            else:
                break
            self._low <<= 1
            self._high = (self._high << 1) | 1
        model.update(symbol)

    def finish(self) -> bytes:
        """Two more bits pin a value inside the final interval; zero padding to a byte."""
        if not self._finished:
            self._finished = True
            self._pending += 1
            self._emit(0 if self._low < _QUARTER else 1)
        bits = self._bits + [0] * (-len(self._bits) % 8)
        return bytes(
            int("".join(map(str, bits[i:i + 8])), 2) for i in range(0, len(bits), 8)
        )


class ArithmeticDecoder:
    """Decode symbols from a codeword made by `ArithmeticEncoder` (reads zeros past its end)."""

    def __init__(self, data: bytes) -> None:
        self._data = data
        self._bit_pos = 0
        self._low = 0
        self._high = _MASK
        self._code = 0
        for _ in range(STATE_BITS):
            self._code = (self._code << 1) | self._next_bit()

    def _next_bit(self) -> int:
        pos = self._bit_pos
        self._bit_pos += 1
        byte = pos >> 3
        if byte >= len(self._data):
            return 0
        return (self._data[byte] >> (7 - (pos & 7))) & 1

    def decode(self, model: Model) -> int:
        span = self._high - self._low + 1
        total = model.total
        target = ((self._code - self._low + 1) * total - 1) // span
        symbol = model.symbol_for(target)
        lo, hi, _ = model.interval(symbol)
        self._high = self._low + span * hi // total - 1
        self._low = self._low + span * lo // total
        while True:
            if self._high < _HALF:
                pass
            elif self._low >= _HALF:
                self._low -= _HALF
                self._high -= _HALF
                self._code -= _HALF
            elif self._low >= _QUARTER and self._high < _HALF + _QUARTER:
                self._low -= _QUARTER
                self._high -= _QUARTER
                self._code -= _QUARTER
            else:
                break
            self._low <<= 1
            self._high = (self._high << 1) | 1
            self._code = (self._code << 1) | self._next_bit()
        model.update(symbol)
        return symbol


class SignedIntegerCoder:
    """Adaptive model for signed integers: |v| <= `radius` directly, others by escape + 16 raw bits.

    The adaptive alphabet is kept small (2*radius+2 symbols) so it learns quickly on
    short clips; rare large values (intra values, big jumps) pay the escape.
    """

    RAW_BITS = 16

    def __init__(self, radius: int = 15, increment: int = 32) -> None:
        self.radius = radius
        self._escape = 2 * radius + 1
        self.model = AdaptiveModel(2 * radius + 2, increment=increment)
        self._raw_hi = UniformModel(1 << (self.RAW_BITS // 2))
        self._raw_lo = UniformModel(1 << (self.RAW_BITS // 2))

    def encode(self, encoder: ArithmeticEncoder, value: int) -> None:
        value = int(value)
        if -self.radius <= value <= self.radius:
            encoder.encode(self.model, value + self.radius)
            return
        offset = value + (1 << (self.RAW_BITS - 1))
        if not 0 <= offset < (1 << self.RAW_BITS):
            raise ValueError(f"value {value} does not fit {self.RAW_BITS} signed bits")
        encoder.encode(self.model, self._escape)
        encoder.encode(self._raw_hi, offset >> 8)
        encoder.encode(self._raw_lo, offset & 0xFF)

    def decode(self, decoder: ArithmeticDecoder) -> int:
        symbol = decoder.decode(self.model)
        if symbol != self._escape:
            return symbol - self.radius
        offset = (decoder.decode(self._raw_hi) << 8) | decoder.decode(self._raw_lo)
        return offset - (1 << (self.RAW_BITS - 1))
