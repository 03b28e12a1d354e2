"""Estimate the model from labelled FAP data: thresholds, f_max, then the CPTs by EM.

``python -m lab.model.learn --csv FAPS.csv [--csv ...] (--labels labels.tsv | --label-column COL) --out DIR``

1. Thresholds per FAP (FAPU): the pair of cut points, among fixed quantiles of the FAP's
   values in labelled expression frames (and >= MIN_CUT, so neutral stays low), with the
   largest mutual information between the level and the label (`estimate_thresholds`).
   Unmeasured FAPs (41/42) keep the prior.
2. f_max per FAP per expression: the F_MAX_QUANTILE quantile of that expression's values
   (stills are apex frames), clipped to [0, F_MAX_CAP x the largest Table VI value of the
   FAP's unit]: the tracker's extreme frames (a lip corner 0.75 MNS up) would otherwise set
   amplitudes the synthesizer's face cannot take. Unmeasured FAPs (41/42) keep the prior.
3. CPTs by EM (Dempster et al.), because the AU layer is hidden: Theta is clamped to the
   label (neutral/unlabelled rows: Theta unknown), the E-step is the model's exact
   posterior over its hidden configurations (`protocol.model.compiled`), the M-step is the
   MAP estimate under a Dirichlet prior = PRIOR_STRENGTH pseudo-counts spread as the
   starting (expert) model. Where every node is observed this is maximum likelihood with
   smoothing; the structural zeros and the deterministic FACS ORs stay fixed, which keeps the
   learned model inside the family the exact fast filter handles. (pyAgrum's
   BNLearner/useEM would smooth the zeros away, so we do not use it here.)
4. Neutral calibration of the onsets (`lab.model.calibrate`).
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import numpy as np

from protocol.facs import MEASURES
from lab.model.calibrate import calibrate_neutral
from lab.model.data import DataError, FapTable, read_fap_csv, read_labels_tsv
from protocol.model.model import ExpressionModel, ModelError, load_default_model
from lab.model.prior import FMAX_BY_FAPU, expert_model
from protocol.model.structure import FAP_NODES, LEVELS, MEASURE_KEYS, NODES
from protocol.vocabulary import EXPRESSIONS

log = logging.getLogger(__name__)

CUT_QUANTILES = np.round(np.arange(0.05, 0.951, 0.05), 2)  # candidate cut points (fixed, not tuned)
F_MAX_QUANTILE = 0.9
F_MAX_CAP = 2.0  # x the Table VI value of the FAP's unit (prior.FMAX_BY_FAPU): a physiological bound
PRIOR_STRENGTH = 50.0  # Dirichlet pseudo-counts per row: best of the fixed grid {4, 20, 50, 100} by LOPO; nested check in README
MIN_VALUES = 5
MIN_CUT = 1.0  # FAPU: a cut point below this is measurement noise


def _mutual_information(levels: np.ndarray, theta: np.ndarray) -> float:
    """I(level; Theta) in nats from the empirical joint of two small integer arrays."""
    joint = np.zeros((len(LEVELS), len(EXPRESSIONS)))
    np.add.at(joint, (levels, theta), 1.0)
    joint /= joint.sum()
    outer = joint.sum(axis=1, keepdims=True) @ joint.sum(axis=0, keepdims=True)
    nz = joint > 0
    return float((joint[nz] * np.log(joint[nz] / outer[nz])).sum())


def estimate_thresholds(data: FapTable, prior: ExpressionModel) -> tuple[dict[str, tuple[float, float]], int]:
    """Cut points per FAP from data (see module doc); returns them and how many were estimated.

    Candidates are the CUT_QUANTILES of the FAP's values in expression frames, kept only above
    MIN_CUT so that a neutral face (every value ~0) stays "low" (the neutral calibration rests
    on that); the pair with the largest I(level; Theta) on the labelled frames wins. A
    supervised discretization (as in Fayyad & Irani's entropy cut points) rather than "rest vs
    moving" by Table V, because real faces move FAPs that Table V does not list for them (eyes
    narrow in disgust and sadness: FAP 19/20), which made the rest quantile land above the
    very motions that tell expressions apart."""
    out, estimated = {}, 0
    theta = data.theta_index()
    for j, k in enumerate(MEASURE_KEYS):
        col = data.values[:, j]
        ok = (theta >= 0) & ~np.isnan(col)
        x, y = col[ok], theta[ok]
        if not MEASURES[k].measured or len(x) < MIN_VALUES or len(set(y.tolist())) < 2:
            out[k] = tuple(prior.thresholds[j])
            continue
        cands = np.unique(np.quantile(x, CUT_QUANTILES))
        cands = cands[cands >= MIN_CUT]
        if len(cands) < 2:  # the FAP hardly ever acts in this data: everything low
            top = max(float(x.max()), MIN_CUT) if len(x) else MIN_CUT
            out[k] = (top + MIN_CUT, top + 2 * MIN_CUT)
            estimated += 1
            continue
        best = (-1.0, 0.0, 0.0)
        for a in range(len(cands)):
            above_a = x >= cands[a]
            for b in range(a + 1, len(cands)):
                score = _mutual_information(above_a.astype(np.int64) + (x >= cands[b]), y)
                if score > best[0]:
                    best = (score, float(cands[a]), float(cands[b]))
        out[k] = (best[1], best[2])
        estimated += 1
    return out, estimated


def estimate_f_max(data: FapTable, prior: ExpressionModel) -> tuple[dict[str, dict[str, float]], int]:
    out, estimated = {}, 0
    for t, e in enumerate(EXPRESSIONS):
        rows = data.values[[lb == e for lb in data.labels]]
        out[e] = {}
        for j, k in enumerate(MEASURE_KEYS):
            col = rows[:, j][~np.isnan(rows[:, j])] if len(rows) else np.array([])
            if MEASURES[k].measured and len(col) >= 3:
                cap = F_MAX_CAP * FMAX_BY_FAPU[MEASURES[k].fapu]
                out[e][k] = float(np.clip(np.quantile(col, F_MAX_QUANTILE), 0.0, cap))
                estimated += 1
            else:
                out[e][k] = float(prior.f_max[t, j])
    return out, estimated


def _learnable_rows(name: str) -> list[int]:
    node = NODES[name]
    if node.role == "expression":
        return [EXPRESSIONS.index(node.expression)]
    if node.role in ("group", "au"):
        return [1]  # the parent-"no" row is a structural zero
    if node.role == "fap":
        return list(range(2 ** len(node.parents)))
    return []  # Theta (set per frame by the filter), FACS ORs (deterministic)


def fit_cpts(levels: np.ndarray, theta: np.ndarray, start: ExpressionModel, *,
             prior: ExpressionModel | None = None, strength: float = PRIOR_STRENGTH,
             iterations: int = 100, tol: float = 1e-7) -> tuple[ExpressionModel, list[float]]:
    """EM for the CPTs. ``levels`` (n, n_fap) ints (-1 unobserved); ``theta`` (n,) expression
    index or -1 (unknown). Returns the fitted model and the log-likelihood per iteration."""
    prior = prior or start
    model, history = start, []
    levels = np.asarray(levels)
    theta = np.asarray(theta)
    # (n_fap * 3, n): row 3j + lv is 1 where FAP j was seen at level lv.  One product with the
    # posterior then gives every FAP level's expected count per configuration (reading the
    # (n, N) posterior once, instead of once per FAP and level).
    seen = np.stack([levels == lv for lv in range(3)], axis=2).reshape(len(levels), -1).T.astype(np.float64)
    for it in range(iterations):
        c = model.compiled
        lik = c.config_likelihood(levels)  # (n, N)
        known = theta >= 0
        lik[known] *= (c.theta_of[None, :] == theta[known, None])
        total = lik.sum(axis=1)
        if np.any(total <= 0):
            raise ModelError("a training row has zero probability under the model")
        history.append(float(np.log(total).sum()))
        post = lik / total[:, None]
        mass = post.sum(axis=0)  # (N,)
        seen_mass = seen @ post  # (n_fap * 3, N)
        cpts = {n: np.array(t) for n, t in model.cpts.items()}
        for name, node in NODES.items():
            rows = _learnable_rows(name)
            if not rows:
                continue
            counts = np.zeros_like(cpts[name])
            if node.role == "fap":
                j = FAP_NODES.index(name)
                for lv in range(3):
                    counts[:, lv] = np.bincount(c.fap_rows[j], weights=seen_mass[3 * j + lv], minlength=len(counts))
            else:
                v = c.values[:, c.col[name]]
                if node.role == "expression":
                    in_row = c.theta_of == rows[0]
                else:
                    in_row = c.values[:, c.col[node.parents[0]]] == 1
                counts[rows[0]] = [mass[in_row & (v == 0)].sum(), mass[in_row & (v == 1)].sum()]
            for r in rows:
                cpts[name][r] = counts[r] + strength * prior.cpts[name][r]
        model = model.replace(cpts=cpts)
        if it > 0 and abs(history[-1] - history[-2]) <= tol * max(1.0, abs(history[-1])):
            break
    return model, history


def learn(data: FapTable, start: ExpressionModel, *, iterations: int = 100,
          strength: float = PRIOR_STRENGTH, source_note: str = "the given data",
          evidence_weight: float | None = None, evidence_note: str = "") -> tuple[ExpressionModel, dict]:
    thresholds, n_th = estimate_thresholds(data, start)
    f_max, n_fm = estimate_f_max(data, start)
    staged = start.replace(thresholds=thresholds, f_max=f_max)
    levels = staged.discretize_array(data.values)
    model, history = fit_cpts(levels, data.theta_index(), staged, strength=strength, iterations=iterations)
    model = calibrate_neutral(model)
    counts = {lb: sum(1 for x in data.labels if x == lb) for lb in (*EXPRESSIONS, "neutral", None)}
    desc = ", ".join(f"{k or 'unlabelled'} {v}" for k, v in counts.items() if v)
    prov = dict(start.provenance)
    prov["thresholds"] = (f"estimated from {source_note} ({len(data)} rows: {desc}) for {n_th} of "
                          f"{len(MEASURE_KEYS)} FAPs: the pair of candidate cut points (quantiles "
                          f"{CUT_QUANTILES[0]:g}..{CUT_QUANTILES[-1]:g} step 0.05 of the expression frames' values, "
                          f">= {MIN_CUT:g} FAPU) with the largest mutual information between level and label; "
                          "the rest kept from: " + start.provenance.get("thresholds", "?"))
    prov["f_max"] = (f"estimated from {source_note}: q{F_MAX_QUANTILE:g} of each expression's values, clipped "
                     f"to [0, {F_MAX_CAP:g} x the largest Table VI value of the FAP's unit] "
                     f"({n_fm} FAP x expression cells); 41/42 and cells with < 3 values kept from the prior")
    note = (f"EM ({len(history)} iterations, log-likelihood {history[0]:.1f} -> {history[-1]:.1f}) on {source_note}, "
            f"Theta clamped to the label, Dirichlet prior of {strength:g} pseudo-counts per row from the "
            "starting model; structural zeros and FACS ORs fixed")
    prov["cpt.expression_au_layers"] = note + "; start: " + start.provenance.get("cpt.expression_au_layers", "?")
    prov["cpt.fap_layer"] = note + "; start: " + start.provenance.get("cpt.fap_layer", "?")
    changes = {}
    if evidence_weight is not None:
        changes["evidence_weight"] = evidence_weight
        prov["evidence_weight"] = f"{evidence_weight:g}: " + (evidence_note or "given on the command line")
    model = model.replace(provenance=prov, **changes)
    report = {"rows": len(data), "thresholds_estimated": n_th, "f_max_estimated": n_fm,
              "iterations": len(history), "loglik": history}
    return model, report


def load_table(csvs: list[str], labels: str | None, label_column: str | None,
               labels_column_in_tsv: str = "posed_label") -> FapTable:
    if labels and label_column:
        raise DataError("give either --labels or --label-column, not both")
    joined = read_labels_tsv(labels, labels_column_in_tsv) if labels else None
    return read_fap_csv(csvs, label_column=label_column, labels=joined)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lab.model.learn", description=__doc__.splitlines()[0])
    parser.add_argument("--csv", action="append", required=True, help="analyzer FAP CSV (repeatable)")
    parser.add_argument("--labels", help="labels TSV joined on file name (column 'path')")
    parser.add_argument("--tsv-label", default="posed_label", help="label column of the TSV (default posed_label)")
    parser.add_argument("--label-column", help="label column inside the CSV instead of --labels")
    parser.add_argument("--out", required=True, help="directory for expression_model.{bif,json}")
    parser.add_argument("--start", choices=("prior", "default"), default="prior",
                        help="start from the expert prior (default) or the committed model")
    parser.add_argument("--iterations", type=int, default=100)
    parser.add_argument("--strength", type=float, default=PRIOR_STRENGTH, help="Dirichlet pseudo-counts per CPT row")
    parser.add_argument("--evidence-weight", type=float, default=None,
                        help="likelihood tempering of the filter, in (0, 1] (see lab.model.evaluate)")
    parser.add_argument("--evidence-note", default="", help="how the evidence weight was chosen (provenance)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    try:
        data = load_table(args.csv, args.labels, args.label_column, args.tsv_label)
        start = expert_model() if args.start == "prior" else load_default_model()
        note = " + ".join(Path(c).name for c in args.csv) + (f" labelled by {Path(args.labels).name}" if args.labels else "")
        model, report = learn(data, start, iterations=args.iterations, strength=args.strength, source_note=note,
                              evidence_weight=args.evidence_weight, evidence_note=args.evidence_note)
        bif, js = model.save(args.out)
    except (DataError, ModelError, OSError) as exc:
        print(f"learn: {exc}", file=sys.stderr)
        return 2
    print(f"learned from {report['rows']} rows: {report['thresholds_estimated']} thresholds, "
          f"{report['f_max_estimated']} f_max cells, EM {report['iterations']} iterations "
          f"(log-likelihood {report['loglik'][0]:.1f} -> {report['loglik'][-1]:.1f})")
    print(f"wrote {bif} and {js}; fingerprint {model.fingerprint.hex()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
