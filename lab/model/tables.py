"""``python -m lab.model.tables [--model DIR]``: Table VI (p_n, p_a, f_max) for all six expressions."""

from __future__ import annotations

import argparse

from protocol.model.model import DEFAULT_DIR, ExpressionModel
from protocol.model.synthesis import table_vi
from protocol.vocabulary import EXPRESSIONS


def format_table_vi(model: ExpressionModel) -> str:
    from protocol.facs import MEASURES
    lines = []
    for e in EXPRESSIONS:
        lines.append(f"{e}: FAP, neutral p_n, apex p_a, f_max (FAPU)")
        for key, p_n, p_a, f_max in table_vi(model, e):
            lines.append(f"  FAP{key:<4} {p_n:7.4f} {p_a:7.4f} {f_max:8.1f} ({MEASURES[key].fapu})")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m lab.model.tables", description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=str(DEFAULT_DIR))
    args = parser.parse_args(argv)
    print(format_table_vi(ExpressionModel.load(args.model)))


if __name__ == "__main__":
    main()
