"""The expression model this synthesizer rebuilds FAPs with, loaded once per process.

Apart from `pipeline` so that the server can say the model's fingerprint in every handshake
without importing the face, the mesh tools or the renderer (its render workers do that).
"""

from __future__ import annotations

import functools

from protocol.model import FapSynthesizer, load_default_model


@functools.lru_cache(maxsize=1)
def default_synthesizer() -> FapSynthesizer:
    return FapSynthesizer(load_default_model())


def default_fingerprint() -> bytes:
    """The fingerprint of the expression model this synthesizer reconstructs FAPs with."""
    return bytes(default_synthesizer().model.fingerprint)
