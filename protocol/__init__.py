"""ninebyte protocol: what the analyzer and the synthesizer agree on.

Pure code: no network, no learning.  The only I/O is file I/O: the recording adapter
(`recording`), the statistics file (`stats_json`), the token file (`credentials`: the session's
shared secret) and the TLS certificate files (`tls`: the one place both ends make their
`ssl.SSLContext`), and reading the package's own tables and model files and the fetched
landmarker bundle (`asset_dir`, `canonical_face`).  It holds the MPEG-4 vocabulary
(`vocabulary`, `facs`, `feature_points`), the 9-byte frame (`frame`), the session header
(`header`) and the synthesizer's reply to it (`reply`), the optional residual layer's bytes
(`residual`), a stream decoder that takes bytes and
yields events (`decoder`), a session's subjects and messages through a broker (`broker`), typed
errors (`errors`), the head-pose convention (`pose_convention`), the coupled expression model's
inference (`model`), and the command-line conventions both programs share (`address`: HOST:PORT;
`environment`: NINEBYTE_* defaults).  Both ends import these; nothing here is ever copied.  How the model is
learned, the asset fetcher, the demo and the experiments are in `lab`.
"""
