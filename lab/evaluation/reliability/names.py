"""Session names from the header (anything a peer sends) never lead outside the output folder.

``cases`` random names (printable and unprintable text, path separators, dot runs, absolute
paths, very long names) go through the server's own naming (`session_id_for`,
`session.output_paths`); an escape is an output path whose resolved parent is not the
output folder, or an id that is empty, ``.``/``..``, or holds a separator or NUL.
"""

from __future__ import annotations

import random
from pathlib import Path

from synthesizer.session import output_paths
from synthesizer.session import session_id_for

_PIECES = ("..", ".", "/", "\\", "\x00", "~", "%2e%2e", "C:", "é", " ", "-", "_", "\u202e", "a", "Z", "9")


def _name(rng: random.Random) -> str:
    kind = rng.random()
    if kind < 0.4:
        return "".join(rng.choice(_PIECES) for _ in range(rng.randint(0, 30)))
    if kind < 0.7:
        return "".join(chr(rng.randint(0, 0x2FFF)) for _ in range(rng.randint(0, 60)))
    if kind < 0.85:
        return "/" + "/".join(rng.choice(("etc", "..", "tmp", "x")) for _ in range(rng.randint(1, 8)))
    return "../" * rng.randint(1, 200) + "passwd"


def run_names(cases: int = 20_000, seed: int = 5) -> dict:
    rng = random.Random(seed)
    out = Path("/srv/ninebyte/sessions")
    escapes, examples = 0, []
    for i in range(cases):
        name = _name(rng)
        sid = session_id_for(name, i)
        bad = (not sid or sid in (".", "..") or any(c in sid for c in "/\\\x00")
               or any(p.resolve().parent != out.resolve() for p in output_paths(out, sid)))
        if bad:
            escapes += 1
            if len(examples) < 5:
                examples.append(repr(name)[:80])
    return {"cases": cases, "escapes": escapes, "examples": examples}
