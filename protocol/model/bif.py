"""Reading and writing the BIF (Bayesian Interchange Format) subset the model uses.

Our own writer, because the file's bytes are the model's identity (its fingerprint):
the output must be byte-for-byte deterministic. Readers elsewhere (pyAgrum's
``gum.loadBN``, pgmpy's ``BIFReader``) read it as ordinary BIF.

Probabilities are written as the shortest decimal of a float32 value: pyAgrum parses
BIF numbers in single precision, so we store exactly what it will read, and our reader
rounds to float32 the same way. Every row is quantised to multiples of 2**-24 summing
to exactly 1 (see `quantize_rows`), so both readers hold identical, normalised numbers.
"""

from __future__ import annotations

import itertools
import re

import numpy as np

from protocol.model.structure import Node

QUANTUM = 2 ** 24


class BifError(ValueError):
    """The BIF text is not the model format this package reads."""


def quantize_rows(table: np.ndarray) -> np.ndarray:
    """Round each row to multiples of 2**-24 that sum to exactly 1 (largest remainder)."""
    table = np.asarray(table, dtype=np.float64)
    if table.ndim != 2 or np.any(~np.isfinite(table)) or np.any(table < 0):
        raise ValueError("a CPT must be a 2-D array of finite non-negative numbers")
    sums = table.sum(axis=1, keepdims=True)
    if np.any(sums <= 0):
        raise ValueError("a CPT row sums to zero")
    scaled = table / sums * QUANTUM
    counts = np.floor(scaled)
    short = (QUANTUM - counts.sum(axis=1)).astype(np.int64)
    order = np.argsort(-(scaled - counts), axis=1, kind="stable")
    for r in range(table.shape[0]):  # give the missing quanta to the largest remainders
        counts[r, order[r, : short[r]]] += 1
    return counts / QUANTUM


def _fmt(p: float) -> str:
    return np.format_float_positional(np.float32(p), unique=True, trim="-")


def write_bif(name: str, nodes: dict[str, Node], cpts: dict[str, np.ndarray]) -> str:
    """BIF text; ``cpts[n]`` has one row per parent configuration (first parent slowest)."""
    out = [f'network "{name}" {{', "}"]
    for node in nodes.values():
        out += [f"variable {node.name} {{",
                f"  type discrete [ {len(node.states)} ] {{ {', '.join(node.states)} }};", "}"]
    for node in nodes.values():
        table = cpts[node.name]
        if node.parents:
            out.append(f"probability ( {node.name} | {', '.join(node.parents)} ) {{")
            configs = itertools.product(*(nodes[p].states for p in node.parents))
            for row, config in zip(table, configs, strict=True):
                out.append(f"  ({', '.join(config)}) {', '.join(_fmt(v) for v in row)};")
        else:
            out.append(f"probability ( {node.name} ) {{")
            out.append(f"  table {', '.join(_fmt(v) for v in table[0])};")
        out.append("}")
    return "\n".join(out) + "\n"


_VARIABLE = re.compile(r"variable\s+(\w+)\s*\{\s*type\s+discrete\s*\[\s*(\d+)\s*\]\s*\{([^}]*)\}\s*;\s*\}")
_PROBABILITY = re.compile(r"probability\s*\(\s*(\w+)\s*(?:\|\s*([\w\s,]+))?\)\s*\{([^}]*)\}")
_ROW = re.compile(r"\(([^)]*)\)\s*([^;]*);")
_TABLE = re.compile(r"table\s+([^;]*);")


def _numbers(text: str) -> list[float]:
    try:
        return [float(np.float32(float(v))) for v in text.replace(",", " ").split()]
    except ValueError as exc:
        raise BifError(f"not a number in a probability table: {exc}") from None


def read_bif(text: str) -> tuple[dict[str, tuple[str, ...]], dict[str, tuple[str, ...]], dict[str, np.ndarray]]:
    """Parse BIF text into (states per variable, parents per variable, CPT rows per variable)."""
    states = {m[1]: tuple(s.strip() for s in m[3].split(",")) for m in _VARIABLE.finditer(text)}
    for name, (_, count) in zip(states, ((m[1], int(m[2])) for m in _VARIABLE.finditer(text))):
        if len(states[name]) != count:
            raise BifError(f"variable {name}: declared {count} states, listed {len(states[name])}")
    parents: dict[str, tuple[str, ...]] = {}
    cpts: dict[str, np.ndarray] = {}
    for m in _PROBABILITY.finditer(text):
        child = m[1]
        pa = tuple(p.strip() for p in m[2].split(",")) if m[2] else ()
        if child not in states or any(p not in states for p in pa):
            raise BifError(f"probability ( {child} ...): unknown variable")
        parents[child] = pa
        n = len(states[child])
        configs = list(itertools.product(*(states[p] for p in pa)))
        body = m[3]
        if pa:
            index = {c: i for i, c in enumerate(configs)}
            table = np.full((len(configs), n), np.nan)
            for row in _ROW.finditer(body):
                config = tuple(s.strip() for s in row[1].split(","))
                values = _numbers(row[2])
                if config not in index or len(values) != n:
                    raise BifError(f"probability ( {child} ...): bad row ({row[1]})")
                table[index[config]] = values
            if np.isnan(table).any():
                raise BifError(f"probability ( {child} ...): missing rows")
        else:
            t = _TABLE.search(body)
            values = _numbers(t[1]) if t else []
            if len(values) != n:
                raise BifError(f"probability ( {child} ): expected {n} numbers")
            table = np.array([values])
        cpts[child] = table
    missing = set(states) - set(cpts)
    if missing:
        raise BifError(f"no probability table for {sorted(missing)}")
    return states, parents, cpts
