"""HOST:PORT: the one way both programs write a TCP address (``--connect``, ``--listen``, NINEBYTE_*)."""

from __future__ import annotations

DEFAULT_HOST = "127.0.0.1"


def parse_host_port(text: str, *, any_port: bool = False) -> tuple[str, int]:
    """"HOST:PORT", ":PORT" or "PORT" (host 127.0.0.1), "[::1]:PORT" (IPv6) -> (host, port).

    PORT is 1..65535; with ``any_port`` (an address to listen on) 0 too, meaning any free port.
    Anything else raises ValueError naming the text.
    """
    host, _, port = text.rpartition(":")
    lowest = 0 if any_port else 1
    if not (port.isascii() and port.isdigit()) or not lowest <= int(port) <= 65535:
        raise ValueError(f"expected HOST:PORT, got {text!r}")
    return host.strip("[]") or DEFAULT_HOST, int(port)
