"""The graph of the expression model (the paper's Fig. 8), derived from Tables III-V.

Layers, top to bottom (every hidden node is binary: "no"/"yes"):

* ``Theta`` - the hypothesis over the six expressions (wire order). Neutral is not a
  seventh state: the paper calls a face neutral when the six are equally likely, and the
  6-byte wire format carries exactly six probabilities, so neutral = uniform Theta.
* expression nodes ``HAP`` ... ``SUP`` - child of Theta: "expression k is being shown".
* group nodes (``HP``/``HA``, ``SDP``/``SDA``, ... ``SPP``/``SPA``) - the primary and
  auxiliary AU groups of Table V.
* per-expression AU nodes (``H6``, ``H12``, ``SD1``, ``F1_5`` ...) - one per entry of
  Table V (``table_v=True``; a combination such as 1+5 is a single node, ``F1_5``), and
  one auxiliary node for every other FACS AU the expression has no single node for
  (``table_v=False``: ``D4``, brow lowering in disgust; ``SD6``, eyes narrowed in sadness;
  surprise's get an auxiliary group ``SPA`` of their own).  Why: Table V is the expert's
  list of what an expression *should* show; real faces show more (the data of lab/model's
  README: brows lowered in disgust, eyes narrowed in sadness and disgust, the lip corners
  pulled in by a dropped jaw), and with only Table V's links such a motion can be explained
  by nothing but the leak shared by every expression, so anger, disgust and sadness stayed
  confused.  The expert prior gives an added link a low probability and the data set it
  (`lab.model.learn`); Table V's links keep their expert prior.
* FACS AU nodes ``AU1`` ... ``AU27`` - a deterministic OR of every per-expression node that
  contains that AU (``AU5`` = OR(H5, SD5, A5, D5, F1_5, F5_7, F5, S5)).  This is our wiring
  decision for a FAP that several AUs (of several expressions) code: the FAP's parents are
  the few FACS AUs of Table III (at most 4, for FAP 5_), not the per-expression nodes,
  because (a) a muscle moves a FAP the same way whatever the emotion, so the FAP tables are
  shared and learnable from few faces, (b) the tables stay small (<= 16 rows), and (c)
  inference stays exact and cheap (see `protocol.model.compiled`).
* FAP nodes ``FAP3`` ... - one per `protocol.facs.MEASURES` key (33, incl. ``FAP41``/``FAP42``
  which the analyzer never observes), 3 states low/middle/high: the FAPs measured against the
  person's own calm face (a neutral photo, the first frames, the running neutral).  The
  synthesis end reads these.
* generic FAP nodes ``GFAP3`` ... - the same measures taken against the generic face (a lone
  still without a neutral photo, ``--neutral generic``), same parents, own tables: against the
  population-average face every measure carries the person's own offset (a wide mouth, low
  brows), so the same AUs give other values.  A frame observes one of the two sets, never
  both; the other is unobserved, which leaves the likelihood as it is.
"""

from __future__ import annotations

from dataclasses import dataclass

from protocol.facs import ACTION_UNITS, AU_FAPS, MEASURES, TABLE_V
from protocol.vocabulary import EXPRESSION_ABBREVIATIONS, EXPRESSIONS

BINARY: tuple[str, str] = ("no", "yes")
LEVELS: tuple[str, str, str] = ("low", "middle", "high")
THETA = "Theta"

# Prefixes of Fig. 8's AU and group nodes (H6, SD1, A2, D9, F20, S5; HP, SDP, AP, DP, FP, SPP).
AU_PREFIX: dict[str, str] = {
    "happiness": "H", "sadness": "SD", "anger": "A", "disgust": "D", "fear": "F", "surprise": "S",
}
_GROUP_PREFIX = {**AU_PREFIX, "surprise": "SP"}


@dataclass(frozen=True)
class Node:
    name: str
    states: tuple[str, ...]
    parents: tuple[str, ...]
    role: str  # "theta" | "expression" | "group" | "au" | "facs" | "fap"
    expression: str | None = None  # the expression whose subtree holds it (hidden layers)
    primary: bool | None = None  # groups and per-expression AUs: primary (True) or auxiliary
    aus: tuple[int, ...] = ()  # per-expression AU nodes: the AUs it combines; FACS nodes: (au,)
    measure: str | None = None  # FAP nodes: the MEASURES key
    table_v: bool = True  # per-expression AU nodes and groups: listed by Table V (False: added for the data)
    evidence: str | None = None  # FAP nodes: "own" or "generic" (what the measure was taken against)


EVIDENCE = ("own", "generic")  # what a frame's FAPs were measured against: the person's calm face, or the generic one


def fap_node_name(key: str, evidence: str = "own") -> str:
    return ("G" if evidence == "generic" else "") + f"FAP{key}"


def _groups(expr: str) -> list[tuple[bool, list[tuple[tuple[int, ...], bool]]]]:
    """(primary, [(AUs, in Table V)]) per group of one expression: Table V's entries, then an
    auxiliary single-AU entry for every FACS AU the expression has no single node for."""
    table = TABLE_V[expr]
    singles = {g[0] for g in table.primary + table.auxiliary if len(g) == 1}
    added = [((au,), False) for au in sorted(ACTION_UNITS) if au not in singles]
    return [(True, [(g, True) for g in table.primary]),
            (False, [(g, True) for g in table.auxiliary] + added)]


def _build() -> dict[str, Node]:
    nodes: dict[str, Node] = {THETA: Node(THETA, EXPRESSIONS, (), "theta")}
    facs_parents: dict[int, list[str]] = {au: [] for au in ACTION_UNITS}
    for expr in EXPRESSIONS:
        e_name = EXPRESSION_ABBREVIATIONS[expr]
        nodes[e_name] = Node(e_name, BINARY, (THETA,), "expression", expr)
        for primary, entries in _groups(expr):
            g_name = _GROUP_PREFIX[expr] + ("P" if primary else "A")
            listed = any(in_table for _, in_table in entries)
            nodes[g_name] = Node(g_name, BINARY, (e_name,), "group", expr, primary, table_v=listed)
            for aus, in_table in entries:
                a_name = AU_PREFIX[expr] + "_".join(map(str, aus))
                assert a_name not in nodes, a_name
                nodes[a_name] = Node(a_name, BINARY, (g_name,), "au", expr, primary, aus, table_v=in_table)
                for au in aus:
                    facs_parents[au].append(a_name)
    for au in sorted(ACTION_UNITS):
        nodes[f"AU{au}"] = Node(f"AU{au}", BINARY, tuple(facs_parents[au]), "facs", aus=(au,))
    for evidence in EVIDENCE:
        for key in MEASURES:
            parents = tuple(f"AU{au}" for au in sorted(AU_FAPS) if key in AU_FAPS[au])
            assert parents, f"FAP {key} is coded by no AU"
            name = fap_node_name(key, evidence)
            nodes[name] = Node(name, LEVELS, parents, "fap", measure=key, evidence=evidence)
    return nodes


# Topological order (parents first); the BIF file lists nodes in this order.
NODES: dict[str, Node] = _build()
MEASURE_KEYS: tuple[str, ...] = tuple(MEASURES)
FAP_NODES: tuple[str, ...] = tuple(fap_node_name(k) for k in MEASURE_KEYS)
GENERIC_FAP_NODES: tuple[str, ...] = tuple(fap_node_name(k, "generic") for k in MEASURE_KEYS)


def leaf_nodes(evidence: str = "own") -> tuple[str, ...]:
    """The FAP nodes a frame measured against `evidence` ("own" or "generic") observes."""
    if evidence not in EVIDENCE:
        raise ValueError(f"evidence must be one of {EVIDENCE}, got {evidence!r}")
    return FAP_NODES if evidence == "own" else GENERIC_FAP_NODES


def subtree(expression: str) -> tuple[str, ...]:
    """The hidden nodes of one expression's subtree (expression node, groups, AUs), parents first."""
    return tuple(n.name for n in NODES.values() if n.expression == expression)
