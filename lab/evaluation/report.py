"""The report: sections of markdown text, tables and figures, written to report.md."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class Section:
    title: str
    lines: list[str] = field(default_factory=list)
    figures: list[tuple[str, Path]] = field(default_factory=list)  # (caption, path)

    def text(self, *lines: str) -> None:
        self.lines.extend(lines)

    def table(self, header: Sequence[str], rows: Sequence[Sequence[object]]) -> None:
        self.lines.append("")
        self.lines.append("| " + " | ".join(header) + " |")
        self.lines.append("|" + "|".join("---" for _ in header) + "|")
        for row in rows:
            self.lines.append("| " + " | ".join(cell(v) for v in row) + " |")
        self.lines.append("")

    def figure(self, caption: str, path: Path) -> None:
        self.figures.append((caption, path))

    def unavailable(self, reason: str) -> None:
        self.lines.append(f"not available: {reason}")


def cell(value: object) -> str:
    if isinstance(value, float):
        if math.isnan(value):
            return "n/a"
        return f"{value:.3f}" if abs(value) < 100 else f"{value:.0f}"
    return str(value).replace("|", "\\|")


def write_report(path: Path, title: str, preamble: Sequence[str], sections: Sequence[Section]) -> Path:
    out = [f"# {title}", "", *preamble, ""]
    for s in sections:
        out += [f"## {s.title}", ""]
        out += s.lines
        out.append("")
        for caption, fig in s.figures:
            rel = fig.relative_to(path.parent) if fig.is_relative_to(path.parent) else fig
            out += [f"![{caption}]({rel.as_posix()})", "", f"*{caption}*", ""]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(out) + "\n")
    return path
