"""The reliability report (issue 12): what a hostile or unlucky day does to ninebyte, measured.

``python -m lab.evaluation.reliability --out out/reliability`` runs each probe against the
system as it is (a real ``python -m synthesizer serve`` process on loopback, real sockets,
the real command lines) and writes ``reliability.md`` (one table, a row per figure, each with
its target and PASS/FAIL) and ``reliability.json`` (every number).

Probes, a module each:
* `fuzz`: random, mutated and truncated streams through the decoders: crashes, hangs, and
  whether any split of the same bytes changes the verdict (chunking disagreements); the same
  kind of streams sent to a real server (`server_fuzz`); random session names (`names`);
* `flood`: a burst of hostile connections while a paced session renders: server memory and
  file descriptors before/after, the paced session's largest gap between rendered frames;
* `lockout`: slow clients holding connections: how long until a real session is accepted;
* `hard_stops`: kill -9, SIGTERM to the process group, a full disk mid-session: frames still
  playable in the session's video, render processes left behind;
* `bad_inputs`: bad files and nonsense flags for both programs: how many end in one clean
  line and a non-zero exit.
"""
