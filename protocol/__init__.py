"""ninebyte protocol: what the analyzer and the synthesizer agree on.

This package does no I/O. It holds the MPEG-4 vocabulary (`vocabulary`, `facs`,
`feature_points`), the 9-byte frame (`frame`), the session header (`header`), the
recording format (`recording`), a stream decoder that takes bytes and yields
events (`decoder`), typed errors (`errors`), and the coupled expression model
(`model`). Both ends import these; nothing here is ever copied.
"""
