"""Wall time per pipeline stage, summed per session (its stats) and per worker.

Apart from `pipeline` so that the server, which only reports these, never imports the renderer.
"""

from __future__ import annotations

STAGES = ("decode", "bn", "deform", "render", "write")


class StageTimer:
    """Wall time per pipeline stage; thread-confined (one per session or run)."""

    def __init__(self) -> None:
        self.total = {s: 0.0 for s in STAGES}
        self.count = {s: 0 for s in STAGES}

    def add(self, stage: str, seconds: float) -> None:
        self.total[stage] = self.total.get(stage, 0.0) + seconds
        self.count[stage] = self.count.get(stage, 0) + 1

    def merge(self, other: "StageTimer") -> None:
        for s in other.total:
            self.total[s] = self.total.get(s, 0.0) + other.total[s]
            self.count[s] = self.count.get(s, 0) + other.count[s]

    def mean_ms(self) -> dict[str, float]:
        """Mean milliseconds per frame for each stage (0 for a stage that never ran)."""
        return {s: (1000.0 * self.total[s] / self.count[s]) if self.count[s] else 0.0 for s in self.total}
