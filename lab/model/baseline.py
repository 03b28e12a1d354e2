"""The issue's reference: a plain multinomial logistic regression on the same FAP columns.

    python -m lab.model.baseline [--cache out/model_cache]

Same photo sets, same held-out rows (`lab.model.heldout.plan`: own neutral, and generic neutral
with the regression fitted on photos measured against the generic face) as the model's
`python -m lab.model.evaluate --all`: standardised FAP columns (NaN -> the training mean),
C = 0.1, trained on the expression photos' labels (tcce: the observers' majority).  It says how
much of what the measurements carry the model's structure keeps, within a set and across sets.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from lab.model.data import DataError, FapTable
from lab.model.heldout import concat, plan, row_name


def softmax_regression(x: np.ndarray, y: np.ndarray, c: float, sample_weight: np.ndarray | None = None) -> np.ndarray:
    """(d + 1, k) weights minimising sum -log softmax + |W|^2 / (2c) (the bias unpenalised),
    scikit-learn's multinomial LogisticRegression(C=c), by L-BFGS (scipy, a runtime dependency).
    ``y``: (n,) label indices of the six expressions, or (n, k) target distributions over k classes
    (soft labels: the cross-entropy to them); ``sample_weight``: (n,) each row's weight in the sum
    (scikit-learn's ``sample_weight``), None: 1 each."""
    from scipy.optimize import minimize
    from scipy.special import log_softmax

    xb = np.hstack([x, np.ones((len(x), 1))])
    target = np.eye(6)[y] if np.ndim(y) == 1 else np.asarray(y, dtype=np.float64)
    k = target.shape[1]
    weight = np.ones((len(x), 1)) if sample_weight is None else np.asarray(sample_weight, dtype=np.float64)[:, None]

    def loss(w_flat):
        w = w_flat.reshape(xb.shape[1], k)
        logp = log_softmax(xb @ w, axis=1)
        reg = np.sum(w[:-1] ** 2) / (2 * c)
        grad = xb.T @ (weight * (np.exp(logp) - target))
        grad[:-1] += w[:-1] / c
        return -np.sum(weight * target * logp) + reg, grad.ravel()

    return minimize(loss, np.zeros(xb.shape[1] * k), jac=True, method="L-BFGS-B").x.reshape(xb.shape[1], k)


def standardisation(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(kept columns mask, mean, sd of the kept ones) of training rows `x`: the columns `x` ever
    measured, their NaN-free mean and spread (a constant column's sd is 1)."""
    keep = ~np.all(np.isnan(x), axis=0)
    mean, sd = np.nanmean(x[:, keep], axis=0), np.nanstd(x[:, keep], axis=0)
    return keep, mean, np.where(sd > 0, sd, 1.0)


def standardised(x: np.ndarray, xt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Training rows `x` and test rows `xt`, each column standardised on `x` (`standardisation`;
    NaN -> the training mean, i.e. 0), the test rows with a bias column."""
    keep, mean, sd = standardisation(x)
    zt = standardise(xt, keep, mean, sd)
    return standardise(x, keep, mean, sd), np.hstack([zt, np.ones((len(zt), 1))])


def standardise(v: np.ndarray, keep: np.ndarray, mean: np.ndarray, sd: np.ndarray) -> np.ndarray:
    """Rows `v` on a `standardisation`'s columns and scale (NaN -> 0, the training mean)."""
    return (np.where(np.isnan(v[:, keep]), mean, v[:, keep]) - mean) / sd


def predicted(x: np.ndarray, y: np.ndarray, xt: np.ndarray, *, c: float = 0.1,
              sample_weight: np.ndarray | None = None) -> np.ndarray:
    """The regression's labels for rows ``xt``, fitted on ``x``, ``y`` (columns standardised on ``x``:
    `standardised`; NaN = the training mean; never-measured columns dropped)."""
    z, zt = standardised(x, xt)
    return (zt @ softmax_regression(z, y, c, sample_weight)).argmax(axis=1)


def loso_accuracy(x: np.ndarray, y: np.ndarray, people: np.ndarray, c: float = 0.1) -> float:
    """Top-1 of the regression with each person's rows held out in turn, fitted on everyone else's."""
    hits = np.zeros(len(y), dtype=bool)
    for p in sorted(set(people)):
        held = people == p
        hits[held] = predicted(x[~held], y[~held], x[held], c=c) == y[held]
    return float(hits.mean())


def fit_predict(train: FapTable, test: FapTable, c: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """(labels, predictions) of `test`'s expression photos from a regression fitted on `train`'s."""
    tr, te = train.theta_index(), test.theta_index()
    return te[te >= 0], predicted(train.values[tr >= 0], tr[tr >= 0], test.values[te >= 0], c=c)


def score_row(kind: str, test: FapTable, others: list[FapTable]) -> float:
    """Top-1 of one held-out row: LOSO over `test`'s people (with `others` whole), or cross-set."""
    if kind == "cross":
        y, yhat = fit_predict(concat(others), test)
        return float(np.mean(y == yhat))
    people = np.array(test.performers)
    hits = []
    for s in sorted(set(people.tolist())):
        held = test.subset(people == s)
        if (held.theta_index() >= 0).any():
            y, yhat = fit_predict(concat([test.subset(people != s), *others]), held)
            hits.append(y == yhat)
    return float(np.mean(np.concatenate(hits)))


def regression_row(row: tuple, load) -> float | None:
    """Top-1 of the regression on one `plan` row, ``load(set, mode)`` -> FapTable; None for the
    reference rows (the shipped ones only: own photos, and generic-measured photos with the
    regression fitted on photos measured so)."""
    kind, test_mode, train_mode, test, train = row
    if train_mode not in ("own", "own+generic") or (test_mode == "own") != (train_mode == "own"):
        return None
    return score_row(kind, load(test, test_mode), [load(t, test_mode) for t in train if t != test])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lab.model.baseline", description=__doc__.splitlines()[0])
    ap.add_argument("--cache", default="out/model_cache", help="where the analyzer's CSVs are kept")
    args = ap.parse_args(argv)
    from lab.model.datasets import cached_loader

    labelled = cached_loader(args.cache, "baseline")
    if labelled is None:
        return 2
    load = lambda name, mode: labelled(name, mode).table  # noqa: E731
    try:
        for row in plan():
            acc = regression_row(row, load)
            if acc is not None:
                print(f"{row_name(*row):<75} logistic regression {acc:6.1%}")
    except (DataError, OSError) as exc:
        print(f"baseline: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
