"""Who may connect: the synthesizer's open-doors policy and the credentials that open them.

As the most trusted servers do (Redis's protected mode, PostgreSQL's pg_hba): what listens
on loopback only is open to this machine's users; anything that listens beyond loopback (the
session port, the preview page, the browser viewer) needs credentials, or `serve` refuses to
start with one line saying what to add.  The credential is the shared-secret token
(`protocol.credentials`): the session port checks the header's TOKEN field before anything
else (`handshake.judge_header`); the preview page and the viewer, when beyond loopback, ask
for it with HTTP Basic authentication (any user name, the token as the password).  TLS
(`--tls-cert/--tls-key`, `protocol.tls`) encrypts the session port and the preview page;
without it a token beyond loopback travels in clear text (a warning at start-up).
"""

from __future__ import annotations

import base64
import binascii
import ipaddress
import socket
import ssl
from dataclasses import dataclass, field

from protocol.credentials import TOKEN_FILE_ENV, load_token, token_matches
from protocol.tls import server_context

__all__ = ["Access", "OpenDoorRefused", "is_loopback", "refusal", "clear_text_warning", "http_authorized",
           "BASIC_CHALLENGE"]

BASIC_CHALLENGE = 'Basic realm="ninebyte", charset="UTF-8"'


class OpenDoorRefused(Exception):
    """The server will not listen beyond loopback without credentials (the message says what to add)."""


@dataclass(frozen=True)
class Access:
    """The credentials a server holds: the token (None: none required) and its TLS context."""

    token: str | None = field(default=None, repr=False)
    tls: ssl.SSLContext | None = None

    @classmethod
    def from_files(cls, token_file: str | None, tls_cert: str | None, tls_key: str | None) -> "Access":
        """Raises `protocol.credentials.CredentialsError` (one line) for a file that cannot be used."""
        return cls(load_token(token_file) if token_file else None,
                   server_context(tls_cert, tls_key) if tls_cert else None)


def is_loopback(host: str) -> bool:
    """Whether binding ``host`` exposes nothing beyond this machine: every address it names is
    loopback ("" and 0.0.0.0 / :: mean every interface: not loopback)."""
    if host in ("", "0.0.0.0", "::"):
        return False
    try:
        infos = socket.getaddrinfo(host, None, proto=socket.IPPROTO_TCP)
    except (OSError, UnicodeError):
        return False  # a name we cannot resolve is not known to be safe (the bind will say more)
    return bool(infos) and all(ipaddress.ip_address(info[4][0].split("%")[0]).is_loopback for info in infos)


def refusal(listeners: dict[str, str], access: Access) -> str | None:
    """The one line `serve` prints instead of starting (None: it may start).  ``listeners``:
    flag -> host it binds, e.g. ``{"--listen": "0.0.0.0", "--preview": "127.0.0.1"}``."""
    exposed = [f"{flag} {host or '*'}" for flag, host in listeners.items() if not is_loopback(host)]
    if not exposed or access.token is not None:
        return None
    return (f"refusing to listen beyond loopback without credentials ({', '.join(exposed)}): add --token-file FILE "
            f"(or {TOKEN_FILE_ENV}), and --tls-cert/--tls-key so the token is not sent in clear text; "
            "or listen on 127.0.0.1")


def clear_text_warning(listeners: dict[str, str], access: Access) -> str | None:
    """A warning when a token is required beyond loopback but the session port has no TLS."""
    if access.token is None or access.tls is not None:
        return None
    exposed = [flag for flag, host in listeners.items() if not is_loopback(host)]
    if not exposed:
        return None
    return (f"{', '.join(exposed)} beyond loopback without TLS: the token and the sessions travel in clear text "
            "(add --tls-cert/--tls-key)")


def http_authorized(token: str | None, authorization: str | None) -> bool:
    """Whether an HTTP request's ``Authorization`` header carries ``token`` (no token: everyone).
    Accepts Basic (any user name, the token as the password: what a browser prompts for) and
    Bearer (scripts)."""
    if token is None:
        return True
    if not authorization:
        return False
    scheme, _, value = authorization.strip().partition(" ")
    if scheme.lower() == "bearer":
        return token_matches(token, value.strip())
    if scheme.lower() != "basic":
        return False
    try:
        decoded = base64.b64decode(value.strip(), validate=True).decode("utf-8")
    except (binascii.Error, UnicodeDecodeError):
        return False
    _, sep, password = decoded.partition(":")
    return bool(sep) and token_matches(token, password)
