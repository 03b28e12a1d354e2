"""TLS for a ninebyte connection: the one place both ends make their `ssl.SSLContext`.

Standard library only; the only I/O is reading the certificate, key and CA files.  Both ends
agree here on what a connection accepts: TLS 1.2 at least, the server's certificate checked
against its host name (the client's default trust store, or ``--tls-ca FILE`` for a private
or self-signed certificate).  A file that cannot be used is a `CredentialsError` in one line.
The contexts are plain `ssl.SSLContext` objects, so any transport that takes one (asyncio
streams, a broker's client) uses the same settings.
"""

from __future__ import annotations

import os
import ssl

from .credentials import CredentialsError

__all__ = ["client_context", "server_context"]


def _floor(context: ssl.SSLContext) -> ssl.SSLContext:
    context.minimum_version = ssl.TLSVersion.TLSv1_2
    return context


def client_context(cafile: str | os.PathLike | None = None, *, flag: str = "--tls-ca") -> ssl.SSLContext:
    """What a client connects with (the analyzer; a synthesizer to its broker): verifies the server's
    certificate and host name, against ``cafile`` when given (a private CA, or the server's
    self-signed certificate itself).  ``flag``: the option that named ``cafile``, for the error."""
    try:
        return _floor(ssl.create_default_context(cafile=os.fspath(cafile) if cafile is not None else None))
    except (OSError, ssl.SSLError) as exc:
        raise CredentialsError(f"{flag} {cafile}: {_why(exc)}") from None


def server_context(certfile: str | os.PathLike, keyfile: str | os.PathLike | None = None) -> ssl.SSLContext:
    """What the synthesizer listens with: its certificate chain and private key (``keyfile``
    None: the key is in ``certfile``)."""
    context = _floor(ssl.create_default_context(ssl.Purpose.CLIENT_AUTH))
    try:
        context.load_cert_chain(os.fspath(certfile), os.fspath(keyfile) if keyfile is not None else None)
    except (OSError, ssl.SSLError) as exc:
        where = f"--tls-cert {certfile}" + (f" / --tls-key {keyfile}" if keyfile is not None else "")
        raise CredentialsError(f"{where}: {_why(exc)}") from None
    return context


def _why(exc: BaseException) -> str:
    if isinstance(exc, ssl.SSLError):  # before OSError: an SSLError is one
        return f"not a usable PEM certificate or key ({exc.reason or 'unreadable PEM'})"
    return exc.strerror or str(exc)
