"""What a rendering (a live session or a replay) reports: frames, timing per stage, why it ended."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from .stage_timer import STAGES, StageTimer


@dataclass
class SessionResult:
    session_id: str
    peer: str
    frames: int = 0
    reason: str = ""
    ok: bool = True
    mp4: Path | None = None
    csv: Path | None = None
    timer: StageTimer = field(default_factory=StageTimer)
    first_frame_at: float | None = None  # perf_counter when the first frame started rendering
    last_frame_at: float | None = None  # ... and when the last one finished
    max_gap_ms: float = 0.0  # live sessions: the longest wait between two rendered frames
    start_ms: float | None = None  # live sessions: from opening the outputs to the first frame written

    @property
    def fps(self) -> float:
        if not self.frames or self.first_frame_at is None or self.last_frame_at is None:
            return 0.0
        span = self.last_frame_at - self.first_frame_at
        return self.frames / span if span > 0 else 0.0

    def summary(self) -> dict:
        return {"session": self.session_id, "peer": self.peer, "frames": self.frames, "reason": self.reason,
                "ok": self.ok, "fps": round(self.fps, 2), "mp4": str(self.mp4) if self.mp4 else None,
                "csv": str(self.csv) if self.csv else None, "max_gap_ms": round(self.max_gap_ms, 1),
                "start_ms": None if self.start_ms is None else round(self.start_ms, 1),
                "stage_ms": {k: round(v, 4) for k, v in self.timer.mean_ms().items()}}


def aggregate_stats(results: list[SessionResult]) -> dict:
    """``{"frames", "fps", "stage_ms", "sessions"}`` over these results."""
    frames = sum(r.frames for r in results)
    timer = StageTimer()
    for r in results:
        timer.merge(r.timer)
    starts = [r.first_frame_at for r in results if r.first_frame_at is not None]
    ends = [r.last_frame_at for r in results if r.last_frame_at is not None]
    span = (max(ends) - min(starts)) if starts and ends else 0.0
    return {
        "frames": frames,
        "fps": round(frames / span, 2) if span > 0 else 0.0,  # rendering rate, start-up excluded
        "stage_ms": {s: round(timer.mean_ms().get(s, 0.0), 4) for s in STAGES},
        "sessions": [r.summary() for r in results],
    }


def merge_stats(result: SessionResult, stats: dict) -> None:
    """Fold a render worker's per-session stats (`engine.RenderEngine.close`) into ``result``."""
    if not stats:
        return
    result.frames = stats.get("frames", result.frames)
    result.first_frame_at, result.last_frame_at = stats.get("first"), stats.get("last")
    timer = StageTimer()
    timer.total.update(stats.get("total", {}))
    timer.count.update(stats.get("count", {}))
    result.timer.merge(timer)
