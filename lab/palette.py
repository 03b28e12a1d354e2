"""One colour per expression, the same in every picture the lab draws (the report's figures, the
demo's bars and plots)."""

from __future__ import annotations

from protocol.vocabulary import EXPRESSIONS

# matplotlib's hex notation, in EXPRESSIONS order
EXPRESSION_COLOURS: dict[str, str] = dict(zip(EXPRESSIONS, ("#e6a700", "#1f77b4", "#d62728", "#2ca02c",
                                                            "#9467bd", "#17becf")))


def bgr(expression: str) -> tuple[int, int, int]:
    """The expression's colour as OpenCV draws it: (blue, green, red), 0..255."""
    rgb = EXPRESSION_COLOURS[expression].lstrip("#")
    r, g, b = (int(rgb[i:i + 2], 16) for i in (0, 2, 4))
    return b, g, r
