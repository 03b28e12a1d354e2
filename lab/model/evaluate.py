"""``python -m lab.model.evaluate``: person-independent top-1 accuracy on labelled stills.

Leave-one-performer-out: for each performer, learn a model (thresholds, f_max, EM from the
expert prior) on every other performer's rows, classify the held-out performer's expression
photos (one DBN step from the uniform prior, i.e. a still), and pool the predictions into a
confusion matrix (rows = posed label, columns = arg max P(Theta)). ``--no-learn`` scores a
given model as is (e.g. the expert prior, which saw no data). It also prints the evidence
weight (likelihood tempering, `protocol.model.dbn`) that best calibrates the held-out
probabilities; the build takes it as ``--evidence-weight``.
"""

from __future__ import annotations

import argparse
import logging
import sys

import numpy as np
from scipy.special import log_softmax

from lab.model.data import DataError, FapTable
from lab.model.learn import PRIOR_STRENGTH, learn, load_table
from protocol.model.direct_reading import mixed_with_uniform
from protocol.model.model import ExpressionModel, ModelError
from lab.model.prior import expert_model
from protocol.vocabulary import EXPRESSIONS

log = logging.getLogger(__name__)


def predict(model: ExpressionModel, data: FapTable) -> np.ndarray:
    """(n, 6) P(Theta | e) of each row as a still."""
    lik = model.compiled.likelihood_many(model.discretize_array(data.values))
    prior = model.predict(np.full(6, 1 / 6))
    joint = lik * prior
    return joint / joint.sum(axis=1, keepdims=True)


def held_out_posteriors(data: FapTable, start: ExpressionModel, *, iterations: int = 40,
                        strength: float = PRIOR_STRENGTH, learn_model: bool = True):
    """Returns (labels (m,), P(Theta | e) (m, 6) untempered, performers (m,)) over the expression rows."""
    performers = sorted({p for p in data.performers if p is not None})
    if learn_model and len(performers) < 2:
        raise DataError("leave-one-performer-out needs a performer for each row (at least two performers)")
    y, post, who = [], [], []
    theta = data.theta_index()
    for p in performers if learn_model else [None]:
        test_mask = np.array([(q == p) if learn_model else True for q in data.performers]) & (theta >= 0)
        if not test_mask.any():
            continue
        if learn_model:
            train = data.subset(np.array([q != p for q in data.performers]))
            model, _ = learn(train, start, iterations=iterations, strength=strength, source_note="fold")
        else:
            model = start
        test = data.subset(test_mask)
        y += list(test.theta_index())
        post.append(predict(model, test))
        who += [p] * len(test)
        log.info("performer %s: %d rows", p, len(test))
    return np.array(y), (np.concatenate(post) if post else np.zeros((0, 6))), who


def leave_one_performer_out(data: FapTable, start: ExpressionModel, *, iterations: int = 40,
                            strength: float = PRIOR_STRENGTH, learn_model: bool = True):
    """Returns (labels (m,), predictions (m,), performers (m,)) over the expression rows."""
    y, post, who = held_out_posteriors(data, start, iterations=iterations, strength=strength, learn_model=learn_model)
    return y, post.argmax(axis=1), who


WEIGHTS = np.round(np.arange(0.05, 1.001, 0.05), 2)


def log_tempered(post: np.ndarray, w: float) -> np.ndarray:
    """log of the (n, 6) posteriors `post` tempered by the evidence weight w (uniform prior)."""
    return log_softmax(w * np.log(np.clip(post, 1e-300, None)), axis=1)


def mean_log_score(y: np.ndarray, log_p: np.ndarray, log_calm: np.ndarray) -> float:
    """The still weights' objective, one term per photo: log P(label) of the expression photos
    (`log_p`, labels `y`) and, for the calm ones (`log_calm`), the mean over Theta of log P (the
    uniform's score: neutral on the wire)."""
    return float((log_p[np.arange(len(y)), y].sum() + log_calm.mean(axis=1).sum()) / (len(y) + len(log_calm)))


def fit_evidence_weight(y: np.ndarray, post: np.ndarray,
                        calm: np.ndarray | None = None) -> tuple[float, float, float]:
    """Temperature scaling (Guo et al. 2017) of held-out stills: the evidence weight w in
    WEIGHTS maximizing the mean log score over every photo, P_w proportional to P(e | Theta) ** w
    (a uniform prior, so P(e | Theta) is proportional to the posterior): log P_w(label | e) on
    the expression photos `post` (labels `y`) and, on the calm photos `calm`, the score against
    the uniform, mean over Theta of log P_w(Theta | e).  Why the calm photos: a calm face means
    neutral, and neutral is uniform Theta on the wire, so they are labelled data like any other
    (a proper score; without them the weight is set by the expression photos alone, and the
    calm ones read as sure as a posed face).  Arg max, hence top-1 accuracy, does not depend on
    w.  Returns (w, mean log score at w, at w = 1)."""
    calm = np.zeros((0, 6)) if calm is None else calm
    def score(w):
        return mean_log_score(y, log_tempered(post, w), log_tempered(calm, w))
    scores = [score(w) for w in WEIGHTS]
    best = int(np.argmax(scores))
    return float(WEIGHTS[best]), scores[best], score(1.0)


DIRECT_WEIGHTS = np.round(np.arange(0.0, 2.001, 0.1), 2)  # the direct reading's exponent b


def log_product(post: np.ndarray, direct: np.ndarray, a: float, b: float, calm: np.ndarray | None = None) -> np.ndarray:
    """log of P proportional to post ** a * direct ** b, row by row (a still read by the BN and by
    its direct reading, `protocol.model.direct_reading`); with the reading's calm probability of
    each row ``calm``, P = calm * uniform + (1 - calm) * that (`ExpressionModel.still_likelihood_many`)."""
    lp = log_softmax(a * np.log(np.clip(post, 1e-300, None)) + b * np.log(np.clip(direct, 1e-300, None)), axis=1)
    return lp if calm is None else np.log(mixed_with_uniform(np.exp(lp), calm))


def fit_product_weights(y: np.ndarray, post: np.ndarray, calm: np.ndarray, direct: np.ndarray,
                        direct_calm: np.ndarray, gate: np.ndarray | None = None,
                        gate_calm: np.ndarray | None = None) -> tuple[float, float, float]:
    """`fit_evidence_weight` for stills read twice: the still weight a in WEIGHTS and the direct
    reading's exponent b in DIRECT_WEIGHTS maximising the same mean log score (P(label) of the
    expression photos, the uniform's score on the calm ones), the product gated by the reading's
    calm probabilities (``gate`` of the expression photos, ``gate_calm`` of the calm ones) where it
    has them.  Unlike a alone, the pair sets the arg max (how much each reading decides).  Returns
    (a, b, mean log score at (a, b))."""
    def score(a, b):
        return mean_log_score(y, log_product(post, direct, a, b, gate), log_product(calm, direct_calm, a, b, gate_calm))
    best = max(((score(a, b), a, b) for a in WEIGHTS for b in DIRECT_WEIGHTS))
    return float(best[1]), float(best[2]), best[0]


def confusion(y: np.ndarray, yhat: np.ndarray) -> np.ndarray:
    m = np.zeros((6, 6), dtype=int)
    np.add.at(m, (y, yhat), 1)
    return m


def format_confusion(m: np.ndarray) -> str:
    short = [e[:4] for e in EXPRESSIONS]
    lines = ["posed \\ predicted " + " ".join(f"{s:>5}" for s in short) + "  recall"]
    for e, row in zip(EXPRESSIONS, m):
        rec = row[EXPRESSIONS.index(e)] / row.sum() if row.sum() else float("nan")
        lines.append(f"{e:>17} " + " ".join(f"{v:5d}" for v in row) + f"  {rec:6.1%}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lab.model.evaluate", description=__doc__.splitlines()[0])
    parser.add_argument("--all", action="store_true",
                        help="every held-out row over the photo sets of ../shared/data (lab.model.heldout): "
                             "LOSO and cross-set, own and generic neutral, confusion matrices, calm photos")
    parser.add_argument("--cache", default="out/model_cache", help="with --all: where the analyzer's CSVs are kept")
    parser.add_argument("--only", nargs="*", default=(), help="with --all: only the rows whose name contains one of these")
    parser.add_argument("--csv", action="append", help="analyzer FAP CSV of the stills (repeatable)")
    parser.add_argument("--labels", help="labels TSV (path, performer, posed_label ...)")
    parser.add_argument("--tsv-label", default="posed_label")
    parser.add_argument("--label-column")
    parser.add_argument("--iterations", type=int, help="EM iterations (default: 40; with --all the build's)")
    parser.add_argument("--strength", type=float, default=PRIOR_STRENGTH)
    parser.add_argument("--no-learn", action="store_true", help="score the model given by --model as is")
    parser.add_argument("--model", help="model directory for --no-learn (default: expert prior)")
    parser.add_argument("--verbose", action="store_true")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(message)s")
    if args.all:
        from lab.model.heldout import main_all
        from lab.model.build import ITERATIONS

        return main_all(args.cache, args.strength, args.iterations or ITERATIONS, tuple(args.only))
    args.iterations = args.iterations or 40
    if not args.csv:
        parser.error("give --csv (and labels), or --all")
    try:
        data = load_table(args.csv, args.labels, args.label_column, args.tsv_label)
        start = ExpressionModel.load(args.model) if args.model else expert_model()
        y, post, _ = held_out_posteriors(data, start, iterations=args.iterations, strength=args.strength,
                                         learn_model=not args.no_learn)
        yhat = post.argmax(axis=1)
    except (DataError, ModelError) as exc:
        print(f"evaluate: {exc}", file=sys.stderr)
        return 2
    if len(y) == 0:
        print("evaluate: no labelled expression rows", file=sys.stderr)
        return 2
    how = "as given (no learning)" if args.no_learn else "leave-one-performer-out"
    print(f"top-1 accuracy {how}: {np.mean(y == yhat):.1%} ({int(np.sum(y == yhat))}/{len(y)}; chance 16.7%)")
    print(format_confusion(confusion(y, yhat)))
    w, at_w, at_1 = fit_evidence_weight(y, post)
    print(f"evidence weight for the filter (held-out calibration): {w:g} (mean log P(label) {at_w:.3f}; "
          f"{at_1:.3f} at weight 1); pass it to `python -m lab.model.build --evidence-weight`")
    return 0


if __name__ == "__main__":
    sys.exit(main())
