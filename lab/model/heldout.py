"""Held-out accuracy of the model's learning recipe over the photo sets (`lab.model.datasets`).

Every figure is held out: a model is learned (`lab.model.learn.learn`, from the expert prior)
on photos of *other* people and scored on the rest.

* within a set, leave-one-subject-out (LOSO): for each person, learn on every other person
  of the training sets and score that person's photos; "trained on" names the sets;
* across sets: learn on whole sets, score another set whose people it never saw.

A photo is scored as a still (one filter step from the uniform prior, `ExpressionFilter.classify`
semantics): top-1 accuracy against its label (tcce: the observers' majority), the confusion
matrix, and, on calm photos, the mean largest probability (neutral = uniform = 0.167; the
target is <= 0.35), with the evidence weight the recipe fits on its own training people.
Photos measured against the person's calm photo ("own") and against the generic face
("generic") are separate rows.  A generic row is read by the model's generic FAP nodes, learned
(`lab.model.learn.learn_generic`) on generic-measured photos of the same training people under
the hidden layer their own-measured photos set - what ships; two reference rows read the same
stills with the own nodes (what shipped before) and with a model learned wholly on
generic-measured photos (`plan`).  wild_stills (`EVALUATION_ONLY`) is scored by a model of all
three sets and learned from by nothing.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from analyzer.tracker import BLENDSHAPE_NAMES
from lab.model.data import FapTable
from lab.model.datasets import LabelledTable
from lab.model.evaluate import fit_evidence_weight, fit_product_weights, log_product, log_tempered
from protocol.model.model import ExpressionModel
from protocol.vocabulary import EXPRESSIONS

log = logging.getLogger(__name__)
SETS = ("tcce", "ckplus", "yale")  # learned from (and scored held out)
EVALUATION_ONLY = ("wild",)  # scored only, generic neutral (no calm photo of anyone), by a model of all of SETS


def concat(tables: list[FapTable]) -> FapTable:
    soft = shapes = extras = None
    if any(t.soft is not None for t in tables):
        soft = np.concatenate([t.soft if t.soft is not None else _one_hot(t) for t in tables])
    if any(t.blendshapes is not None for t in tables):
        shapes = np.concatenate([t.blendshape_columns(BLENDSHAPE_NAMES) for t in tables])
    if any(t.extras is not None for t in tables):
        extras = np.concatenate([t.extra_columns() for t in tables])
    return FapTable(np.concatenate([t.values for t in tables]), [x for t in tables for x in t.labels],
                    [x for t in tables for x in t.performers], [x for t in tables for x in t.sources], soft, shapes,
                    extras)


def _one_hot(t: FapTable) -> np.ndarray:
    theta = t.theta_index()
    out = np.zeros((len(t), 6))
    out[theta >= 0, theta[theta >= 0]] = 1.0
    return out


@dataclass
class Scores:
    """Held-out probabilities of one row of the table."""

    name: str
    y: np.ndarray  # (m,) label index of the expression photos
    p: np.ndarray  # (m, 6) P(Theta | e) of those photos
    calm: np.ndarray  # (k, 6) P(Theta | e) of the calm photos
    notes: list[str] = field(default_factory=list)

    @property
    def accuracy(self) -> float:
        return float(np.mean(self.p.argmax(axis=1) == self.y)) if len(self.y) else float("nan")

    @property
    def calm_max(self) -> float:
        return float(self.calm.max(axis=1).mean()) if len(self.calm) else float("nan")

    def confusion(self) -> np.ndarray:
        m = np.zeros((6, 6), dtype=int)
        np.add.at(m, (self.y, self.p.argmax(axis=1)), 1)
        return m


def still_posteriors(model: ExpressionModel, table: FapTable, evidence: str = "own") -> np.ndarray:
    """(n, 6) P(Theta | e) of each row as a still read by the `evidence` FAP nodes, as the analyzer
    reads one (`ExpressionModel.still_likelihood_many`, uniform prior)."""
    lik = model.still_likelihood_many(table.values, evidence, _blendshapes(model, table), table.extra_columns())
    return lik / lik.sum(axis=1, keepdims=True)


def _blendshapes(model: ExpressionModel, table: FapTable) -> np.ndarray | None:
    """The table's blendshape scores in the order the model reads them (its own estimate's), None without one."""
    estimate = model.own_estimate
    return None if estimate is None else table.blendshape_columns(estimate.blendshapes)


def direct_posteriors(model: ExpressionModel, table: FapTable,
                      evidence: str = "own") -> tuple[np.ndarray, np.ndarray | None] | None:
    """((n, 6) the direct reading's evidence of each row, normalised; (n,) its calm probability, None
    for a reading without a calm class) where the model reads `evidence` stills so (None: it does not)."""
    reading = model.direct_reading_for(evidence)
    return None if reading is None else reading_posteriors(reading, table, _blendshapes(model, table))


def reading_posteriors(reading, table: FapTable, blendshapes: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
    """((n, 6) a direct reading's evidence of each row of `table`, normalised; (n,) its calm
    probability, None for a reading without a calm class).  ``blendshapes``: the rows' scores in the
    reading's order (a reading of none ignores them)."""
    log_evidence, calm = reading.read(table.values, blendshapes, table.extra_columns())
    q = np.exp(log_evidence)
    return q / q.sum(axis=1, keepdims=True), calm


def untempered(model: ExpressionModel) -> ExpressionModel:
    """The model's readings at weight 1 and without its direct readings, whose weights are fitted beside the still weights."""
    return model.replace(evidence_weight=1.0, generic_evidence_weight=None, direct_reading=None,
                         generic_direct_reading=None)


def _score(model: ExpressionModel, table: FapTable, evidence: str):
    """(labels, P of the expression photos, P of the calm photos, the direct reading's P and calm
    probability (or None) of the expression photos, then of the calm photos; or None)."""
    p = still_posteriors(untempered(model), table, evidence)
    direct = direct_posteriors(model, table, evidence)
    theta = table.theta_index()
    calm = table.calm_mask()
    if direct is None:
        return theta[theta >= 0], p[theta >= 0], p[calm], None
    q, c = direct
    return theta[theta >= 0], p[theta >= 0], p[calm], (q[theta >= 0], q[calm], _rows(c, theta >= 0), _rows(c, calm))


# train mode -> (what the own FAP nodes learn on, what the generic FAP nodes learn on: None = the expert prior)
TRAIN_MODES = {"own": ("own", None), "generic": ("generic", None), "own+generic": ("own", "generic")}


def reading_nodes(test_mode: str, train_mode: str) -> str:
    """Which FAP nodes read a row's photos: the generic ones where they were learned for them."""
    return "generic" if test_mode == "generic" and TRAIN_MODES[train_mode][1] else "own"


def training_tables(load, train_mode: str, test: str, train: tuple[str, ...],
                    held_out: str | None = None) -> tuple[list[FapTable], list[FapTable]]:
    """(own-node tables, generic-node tables) of a model: the sets `train` (the test set first)
    measured as `train_mode` says, without the person `held_out` of the test set."""
    def table(name: str, mode: str) -> FapTable:
        t = load(name, mode).table
        return t if name != test or held_out is None else t.subset(np.array(t.performers) != held_out)

    names = [n for n in train if n == test] + [n for n in train if n != test]
    own_mode, generic_mode = TRAIN_MODES[train_mode]
    return [table(n, own_mode) for n in names], [table(n, generic_mode) for n in names] if generic_mode else []


def cross_set(name: str, fit, load, row: tuple) -> Scores:
    """Learn on whole sets, score another set (a model with a direct reading: its weights fitted
    on person-disjoint folds of the training photos, as the build fits them)."""
    kind, test_mode, train_mode, test, train = row
    own, generic = training_tables(load, train_mode, test, train)
    model = fit(own, generic)
    evidence = reading_nodes(test_mode, train_mode)
    y, p, _, q = _score(model, load(test, test_mode).table, evidence)
    notes = ["calm photos: see the LOSO rows (the still weight is fitted held out there)"]
    if q is not None:
        from lab.model.build import held_out_weights

        weights = held_out_weights(concat(own), concat(generic) if generic else None,
                                   lambda o, g: fit([o], [] if g is None else [g]), over="+".join(train))
        a, b, why = weights[evidence == "generic"]
        p = np.exp(log_product(p, q[0], a, b, q[2]))
        notes.append(f"still weight {a:g}, direct reading ** {b:g}: {why}")
    return Scores(name, y, p, np.zeros((0, 6)), notes)


def leave_one_subject_out(name: str, fit, load, row: tuple) -> Scores:
    """For each person of the test set: learn on the set's other people and on the other
    training sets (whole), each measured as the row's train mode says, and score that person's
    photos of the test mode.  The still weight of each person's probabilities (and the direct
    reading's exponent, where the model reads stills so) is fitted on every *other* person's
    held-out probabilities (cross-validated temperature scaling), so no person's own labels set it."""
    kind, test_mode, train_mode, test, train = row
    table = load(test, test_mode).table
    subjects = sorted({s for s in table.performers if s is not None})
    people = np.array(table.performers)
    evidence = reading_nodes(test_mode, train_mode)
    parts: dict[str, list] = {k: [] for k in ("y", "p", "calm", "q", "q_calm", "c", "c_calm", "who", "calm_who")}
    for s in subjects:
        model = fit(*training_tables(load, train_mode, test, train, s))
        ys, ps, cs, qs = _score(model, table.subset(people == s), evidence)
        for k, v in zip(("y", "p", "calm"), (ys, ps, cs)):
            parts[k].append(v)
        for k, v in zip(("q", "q_calm", "c", "c_calm"), qs or ()):
            if v is not None:
                parts[k].append(v)
        parts["who"] += [s] * len(ys)
        parts["calm_who"] += [s] * len(cs)
        log.info("%s: subject %s done", name, s)
    y, p, calm = (np.concatenate(parts[k]) for k in ("y", "p", "calm"))
    direct = tuple(np.concatenate(parts[k]) if parts[k] else None for k in ("q", "q_calm", "c", "c_calm")) \
        if parts["q"] else None
    return tempered_per_person(Scores(name, y, p, calm), subjects, np.array(parts["who"]), np.array(parts["calm_who"]), direct)


def tempered_per_person(s: Scores, subjects: list[str], who: np.ndarray, calm_who: np.ndarray,
                        direct: tuple | None = None) -> Scores:
    """Each person's probabilities tempered by the weight the *untempered* probabilities of the
    others give (so the order of the people does not matter); with the direct reading's
    probabilities ``direct`` (expression, calm photos, then its calm probabilities of both or None),
    the pair (still weight, exponent)."""
    p, calm = s.p.copy(), s.calm.copy()
    chosen = []
    for person in subjects:
        mine, others, calm_mine, calm_others = who == person, who != person, calm_who == person, calm_who != person
        if direct is None:
            w = fit_evidence_weight(s.y[others], s.p[others], s.calm[calm_others])[0]
            p[mine], calm[calm_mine] = np.exp(log_tempered(s.p[mine], w)), np.exp(log_tempered(s.calm[calm_mine], w))
            chosen.append((w,))
        else:
            q, q_calm, c, c_calm = direct
            a, b, _ = fit_product_weights(s.y[others], s.p[others], s.calm[calm_others], q[others], q_calm[calm_others],
                                          _rows(c, others), _rows(c_calm, calm_others))
            p[mine] = np.exp(log_product(s.p[mine], q[mine], a, b, _rows(c, mine)))
            calm[calm_mine] = np.exp(log_product(s.calm[calm_mine], q_calm[calm_mine], a, b, _rows(c_calm, calm_mine)))
            chosen.append((a, b))
    what = "still weight" if direct is None else "(still weight, direct reading's exponent)"
    spread = ", ".join(f"{min(w):g}..{max(w):g}" for w in zip(*chosen))
    return Scores(s.name, s.y, p, calm, s.notes + [f"{what} per person (fitted on the others): {spread}"])


def _rows(v: np.ndarray | None, sel: np.ndarray) -> np.ndarray | None:
    return None if v is None else v[sel]


def format_confusion(m: np.ndarray) -> str:
    short = [e[:4] for e in EXPRESSIONS]
    lines = ["  label \\ predicted " + " ".join(f"{s:>5}" for s in short) + "  recall"]
    for e, row in zip(EXPRESSIONS, m):
        if not row.sum():
            continue
        lines.append(f"  {e:>17} " + " ".join(f"{v:5d}" for v in row) + f"  {row[EXPRESSIONS.index(e)] / row.sum():6.1%}")
    return "\n".join(lines)


def format_row(s: Scores) -> str:
    calm = f"{s.calm_max:.3f} ({len(s.calm)})" if len(s.calm) else "-"
    return f"{s.name:<72} {len(s.y):>5} {s.accuracy:>8.1%} {calm:>14}"


HEADER = f"{'held-out row':<72} {'n':>5} {'top-1':>8} {'calm max P':>14}"


def plan() -> list[tuple[str, str, str, str, tuple[str, ...]]]:
    """Rows: (kind, test mode, train mode, test set, training sets); kind "loso" or "cross";
    train mode a `TRAIN_MODES` key.  Test mode "generic" with train mode "own+generic" is what
    ships: a still without a calm photo is measured against the generic face and read by the
    generic FAP nodes, learned on generic-measured photos under the hidden layer the own
    photos set.  Two reference rows: the same stills read by the own nodes ("own", what shipped
    before), and a model whose own nodes were learned on generic-measured photos ("generic")."""
    rows = []
    for test_mode, train_mode in (("own", "own"), ("generic", "own+generic")):
        rows += [("loso", test_mode, train_mode, test, SETS) for test in SETS]
        rows += [("cross", test_mode, train_mode, "ckplus", ("tcce",)),
                 ("cross", test_mode, train_mode, "tcce", ("ckplus",)),
                 ("cross", test_mode, train_mode, "yale", ("tcce", "ckplus"))]
    rows += [("cross", "generic", "own+generic", name, SETS) for name in EVALUATION_ONLY]
    return rows + [("loso", "generic", "own", "tcce", SETS), ("loso", "generic", "generic", "tcce", SETS)]


def row_name(kind: str, test_mode: str, train_mode: str, test: str, train: tuple[str, ...]) -> str:
    # a generic row names what its FAP nodes learned on (`TRAIN_MODES`); an own row is plain
    trained = "+".join(train) + ("" if train_mode == test_mode == "own" else f" ({train_mode})")
    return f"{test} ({test_mode} neutral), {'LOSO' if kind == 'loso' else 'cross-set'}, trained on {trained}"


def run_plan(rows, load, fit) -> list[Scores]:
    """Score every planned row; ``load(set, mode)`` -> LabelledTable, ``fit(own tables,
    generic tables)`` -> model (no generic tables: the generic FAP nodes stay the prior's)."""
    out = []
    for row in rows:
        run = leave_one_subject_out if row[0] == "loso" else cross_set
        s = run(row_name(*row), fit, load, row)
        log.info("%s", format_row(s))
        out.append(s)
    return out


def recipe(strength: float, iterations: int, **switches):
    """The learning recipe every row applies to its training photos, as the build does
    (`lab.model.build.fit_model`; ``switches``: its variants, for `lab.model.trials`)."""
    from lab.model.build import fit_model
    from lab.model.prior import expert_model

    start = expert_model()

    def fit(own: list[FapTable], generic: list[FapTable]) -> ExpressionModel:
        return fit_model(concat(own), concat(generic) if generic else None, start,
                         strength=strength, iterations=iterations, **switches)
    return fit


def main_all(cache: str, strength: float, iterations: int, only: tuple[str, ...] = (), fit=None,
             transform=None, flags: tuple[str, ...] = ()) -> int:
    """Every row of `plan` (those whose name contains one of `only`, if given), learned by
    `recipe` or by ``fit`` (a trial's recipe, `lab.model.trials`), each table passed through
    ``transform(LabelledTable) -> LabelledTable`` if given, the photos measured with the analyzer's
    ``flags`` (a trial's measurement)."""
    import sys

    from lab.model.data import DataError
    from lab.model.datasets import cached_loader

    load = cached_loader(cache, "evaluate", transform, flags)
    if load is None:
        return 2
    try:
        rows = [r for r in plan() if not only or any(o in row_name(*r) for o in only)]
        scores = run_plan(rows, load, fit or recipe(strength, iterations))
    except (DataError, OSError) as exc:
        print(f"evaluate: {exc}", file=sys.stderr)
        return 2
    print(HEADER)
    for s in scores:
        print(format_row(s))
    for s in scores:
        print(f"\n{s.name}: top-1 {s.accuracy:.1%} of {len(s.y)}" + "".join(f"; {n}" for n in s.notes))
        print(format_confusion(s.confusion()))
    return 0
