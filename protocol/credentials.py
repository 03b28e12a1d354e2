"""The shared secret (token) a session may carry, and how both ends read and compare it.

A token is a plain shared secret: printable ASCII text that the analyzer and the
synthesizer both hold in a file (``--token-file FILE`` or ``NINEBYTE_TOKEN_FILE``), made
for instance with ``python -c "import secrets; print(secrets.token_urlsafe(32))" > FILE``.
Nothing here is TCP-specific: the direct TCP path carries the token in the session
header's TOKEN field (`protocol.header`), a broker maps it onto its own credentials.

A recording never holds the token (a recording gets shared; a token must not be):
`protocol.recording.RecordingWriter` drops the field, so a recording is the wire bytes
less the credential.  The token is compared in constant time (`token_matches`) and never
printed: `SessionHeader`'s repr leaves it out, and no error message quotes it.

The only I/O: reading the token file.
"""

from __future__ import annotations

import hashlib
import hmac
import logging
import os
import stat

__all__ = ["TOKEN_FILE_ENV", "MIN_TOKEN_CHARS", "MAX_TOKEN_BYTES", "CredentialsError", "token_problem",
           "load_token", "token_matches", "auth_failure"]

log = logging.getLogger(__name__)

TOKEN_FILE_ENV = "NINEBYTE_TOKEN_FILE"
MIN_TOKEN_CHARS = 16  # what a file read by `load_token` must hold (a guessable secret is no secret)
MAX_TOKEN_BYTES = 256  # what the wire carries


class CredentialsError(Exception):
    """A token file that cannot be used (unreadable, empty, too short, not printable ASCII)."""


def token_problem(token: object) -> str | None:
    """Why ``token`` cannot travel in a header (None if it can).  Never quotes the token."""
    if not isinstance(token, str):
        return f"a token is text, got {type(token).__name__}"
    if not 1 <= len(token) <= MAX_TOKEN_BYTES:
        return f"a token is 1..{MAX_TOKEN_BYTES} characters, got {len(token)}"
    if not all("!" <= c <= "~" for c in token):
        return "a token is printable ASCII without spaces"
    return None


def load_token(path: str | os.PathLike) -> str:
    """The token in the file at ``path`` (surrounding whitespace, e.g. the final newline, dropped);
    `CredentialsError` with one line saying what is wrong.  A file others may read is a warning."""
    try:
        raw = open(path, "rb").read(4 * MAX_TOKEN_BYTES + 1)
        mode = os.stat(path).st_mode
    except OSError as exc:
        raise CredentialsError(f"token file {path}: {exc.strerror or exc}") from None
    try:
        token = raw.decode("ascii").strip()
    except UnicodeDecodeError:
        raise CredentialsError(f"token file {path}: a token is printable ASCII without spaces") from None
    problem = token_problem(token) if token else "the file is empty"
    if problem is None and len(token) < MIN_TOKEN_CHARS:
        problem = f"a token needs at least {MIN_TOKEN_CHARS} characters, this one has {len(token)}"
    if problem is not None:
        raise CredentialsError(f"token file {path}: {problem}")
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        log.warning("token file %s can be read by others (mode %o); chmod 600 it", path, stat.S_IMODE(mode))
    return token


def token_matches(expected: str, offered: str | None) -> bool:
    """Whether ``offered`` is ``expected``, in constant time (digests first, so neither the
    content nor the length of the expected token shows in the timing)."""
    if offered is None:
        return False
    return hmac.compare_digest(hashlib.sha256(expected.encode()).digest(),
                               hashlib.sha256(offered.encode()).digest())


def auth_failure(expected: str | None, offered: str | None) -> str | None:
    """Why a session offering ``offered`` is refused where ``expected`` is required (None: let in).
    No token required (``expected`` None) lets everyone in."""
    if expected is None:
        return None
    if offered is None:
        return "this synthesizer requires a token: give the analyzer --token-file FILE (or NINEBYTE_TOKEN_FILE)"
    if not token_matches(expected, offered):
        return "the session's token does not match this synthesizer's"
    return None
