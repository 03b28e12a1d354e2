"""Estimate the model from labelled FAP data: thresholds, f_max, then the CPTs by EM.

``python -m lab.model.learn --csv FAPS.csv [--csv ...] (--labels labels.tsv | --label-column COL) --out DIR``

1. Thresholds per FAP (FAPU): the pair of cut points, among fixed quantiles of the FAP's
   values in labelled expression frames (and >= MIN_CUT, so neutral stays low), with the
   largest mutual information between the level and the label, calm photos a seventh label
   (`estimate_thresholds`).
   Unmeasured FAPs (41/42) keep the prior.
2. f_max per FAP per expression: the F_MAX_QUANTILE quantile of that expression's values
   (stills are apex frames), clipped to [0, F_MAX_CAP x the largest Table VI value of the
   FAP's unit]: the tracker's extreme frames (a lip corner 0.75 MNS up) would otherwise set
   amplitudes the synthesizer's face cannot take. Unmeasured FAPs (41/42) keep the prior.
3. CPTs by EM (Dempster et al.), because the AU layer is hidden: Theta is clamped to the
   label, or weighted by a soft label (tcce_dev's observer shares), the E-step is the
   model's exact posterior over its hidden branches and components (`lab.model.counts`),
   the M-step is the MAP estimate under a Dirichlet prior = PRIOR_STRENGTH pseudo-counts
   spread as the starting (expert) model.  Calm photos are faces on which no expression
   node acts: they are counted on each FAP table's no-AU row (the leak, i.e. how much a calm
   face measured against another calm photo moves), which is what keeps calm faces calm. Where every node is observed this is maximum likelihood with
   smoothing; the structural zeros and the deterministic FACS ORs stay fixed, which keeps the
   learned model inside the family the exact fast filter handles. (pyAgrum's
   BNLearner/useEM would smooth the zeros away, so we do not use it here.)
4. Neutral calibration of the onsets (`lab.model.calibrate`).
5. The generic FAP nodes (`learn_generic`): cut points and EM as above on the photos measured
   against the generic face, under the hidden layer of 3-4, then their tables refined for the
   conditional likelihood of the label (`lab.model.discriminative`, the hidden layer fixed).
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import numpy as np

from protocol.facs import MEASURES
from lab.model.calibrate import calibrate_neutral
from lab.model.counts import CountMap, Counts, expected_counts
from lab.model.data import NEUTRAL, DataError, FapTable, read_fap_csv, read_labels_tsv
from lab.model.discriminative import ALPHA as DISCRIMINATIVE_ALPHA
from lab.model.discriminative import refine_on
from protocol.model.model import ExpressionModel, ModelError, load_default_model
from lab.model.prior import FMAX_BY_FAPU, expert_model
from protocol.model.structure import LEVELS, MEASURE_KEYS, NODES, leaf_nodes
from protocol.vocabulary import EXPRESSIONS

log = logging.getLogger(__name__)

CUT_QUANTILES = np.round(np.arange(0.05, 0.951, 0.05), 2)  # candidate cut points (fixed, not tuned)
F_MAX_QUANTILE = 0.9
F_MAX_CAP = 2.0  # x the Table VI value of the FAP's unit (prior.FMAX_BY_FAPU): a physiological bound
PRIOR_STRENGTH = 5.0  # Dirichlet pseudo-counts per row (see lab/model/README.md for the grid and the nested check)
MIN_VALUES = 5
MIN_CUT = 1.0  # FAPU: a cut point below this is measurement noise


def _mutual_information(levels: np.ndarray, theta: np.ndarray) -> float:
    """I(level; label) in nats from the empirical joint of two small integer arrays (label 6:
    a calm photo)."""
    joint = np.zeros((len(LEVELS), len(EXPRESSIONS) + 1))
    np.add.at(joint, (levels, theta), 1.0)
    joint /= joint.sum()
    outer = joint.sum(axis=1, keepdims=True) @ joint.sum(axis=0, keepdims=True)
    nz = joint > 0
    return float((joint[nz] * np.log(joint[nz] / outer[nz])).sum())


def estimate_thresholds(data: FapTable, prior: ExpressionModel) -> tuple[dict[str, tuple[float, float]], int]:
    """Cut points per FAP from data (see module doc); returns them and how many were estimated.

    Candidates are the CUT_QUANTILES of the FAP's values in expression frames, kept only above
    MIN_CUT so that a neutral face (every value ~0) stays "low" (the neutral calibration rests
    on that); the pair with the largest I(level; label) on the labelled frames wins, the calm
    photos (if any) counting as a seventh label: a cut inside the spread of calm faces
    measured against another calm photo of the same person would make noise read as an
    expression, and the criterion sees that it tells calm from expression less well. A
    supervised discretization (as in Fayyad & Irani's entropy cut points) rather than "rest vs
    moving" by Table V, because real faces move FAPs that Table V does not list for them (eyes
    narrow in disgust and sadness: FAP 19/20), which made the rest quantile land above the
    very motions that tell expressions apart."""
    out, estimated = {}, 0
    theta = data.theta_index()
    theta = np.where(np.array([lb == NEUTRAL for lb in data.labels], dtype=bool), len(EXPRESSIONS), theta)
    for j, k in enumerate(MEASURE_KEYS):
        col = data.values[:, j]
        ok = (theta >= 0) & ~np.isnan(col)
        x, y = col[ok], theta[ok]
        if not MEASURES[k].measured or len(x) < MIN_VALUES or len(set(y.tolist())) < 2:
            out[k] = tuple(prior.thresholds[j])
            continue
        cands = np.unique(np.quantile(x[y < len(EXPRESSIONS)], CUT_QUANTILES))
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


def _theta_weights(model: ExpressionModel, levels: np.ndarray, theta: np.ndarray,
                   soft: np.ndarray | None = None, evidence: str = "own") -> np.ndarray:
    """(n, 6): the row's soft label where given (its label's one-hot where not); a row
    without one (neutral, unlabelled) gets the model's posterior from a uniform prior (the
    E-step's Theta)."""
    rho = np.zeros((len(theta), 6))
    known = theta >= 0
    rho[known, theta[known]] = 1.0
    if soft is not None:
        given = soft.sum(axis=1) > 0
        rho[given] = soft[given] / soft[given].sum(axis=1, keepdims=True)
        known = known | given
    if (~known).any():
        lik = model.compiled.likelihood_many(levels[~known], evidence)
        rho[~known] = lik / lik.sum(axis=1, keepdims=True)
    return rho


def _leak_counts(calm_levels: np.ndarray | None, evidence: str = "own") -> dict[str, np.ndarray]:
    """FAP node -> (3,) how often the calm photos show each level of it."""
    if calm_levels is None or len(calm_levels) == 0:
        return {}
    lv = np.asarray(calm_levels)
    return {name: np.array([(lv[:, j] == level).sum() for level in range(len(LEVELS))], dtype=np.float64)
            for j, name in enumerate(leaf_nodes(evidence))}


def m_step(model: ExpressionModel, counts: Counts, prior: ExpressionModel, strength: float,
           hidden: bool = True) -> ExpressionModel:
    """MAP tables from expected counts under a Dirichlet prior of `strength` pseudo-counts per
    row spread as `prior`; structural zeros and the FACS ORs stay as they are.  ``hidden``
    False: only the FAP tables of the counts' evidence are re-estimated."""
    cpts = {n: np.array(t) for n, t in model.cpts.items()}
    for name, c in counts.fap.items():
        cpts[name] = c + strength * prior.cpts[name]
    for name in counts.yes if hidden else ():
        r = EXPRESSIONS.index(NODES[name].expression) if NODES[name].role == "expression" else 1
        yes = counts.yes[name][r] + strength * prior.cpts[name][r, 1]
        cpts[name][r] = [counts.total[name][r] + strength - yes, yes]
    return model.replace(cpts=cpts)


def fit_cpts(levels: np.ndarray, theta: np.ndarray, start: ExpressionModel, *,
             prior: ExpressionModel | None = None, strength: float = PRIOR_STRENGTH,
             iterations: int = 100, tol: float = 1e-7, soft: np.ndarray | None = None,
             calm_levels: np.ndarray | None = None, evidence: str = "own",
             hidden: bool = True) -> tuple[ExpressionModel, list[float]]:
    """EM for the CPTs. ``levels`` (n, n_fap) ints (-1 unobserved); ``theta`` (n,) expression
    index or -1 (unknown); ``soft`` (n, 6) optional soft labels (a zero row: unknown).
    ``calm_levels`` (m, n_fap): calm photos, i.e. faces on which no expression node acts (the
    paper's neutral): they are observations of each FAP table's no-AU row (its leak), counted
    there directly - no hidden variable to infer, and no say in the onsets.  ``evidence``: the
    FAP nodes the levels are observations of; ``hidden`` False keeps the hidden layer as it is
    (the generic leaves are learned under the hidden layer the own ones set).
    Returns the fitted model and the log-likelihood per iteration."""
    prior = prior or start
    model, history = start, []
    levels = np.asarray(levels)
    theta = np.asarray(theta)
    leak = _leak_counts(calm_levels, evidence)
    for it in range(iterations):
        cmap = CountMap(model.compiled, model.cpts)
        try:
            counts = expected_counts(cmap, levels, _theta_weights(model, levels, theta, soft, evidence), evidence)
        except ValueError as exc:
            raise ModelError(f"EM: {exc}") from None
        for name, c in leak.items():
            counts.fap[name][0] += c
        history.append(counts.loglik)
        model = m_step(model, counts, prior, strength, hidden)
        if it > 0 and abs(history[-1] - history[-2]) <= tol * max(1.0, abs(history[-1])):
            break
    return model, history


def learn(data: FapTable, start: ExpressionModel, *, iterations: int = 100,
          strength: float = PRIOR_STRENGTH, source_note: str = "the given data",
          evidence_weight: float | None = None, evidence_note: str = "",
          calm_in_em: bool = False, calm_leak: bool = True) -> tuple[ExpressionModel, dict]:
    """Cut points (from every row, calm photos included), f_max, then the CPTs by EM on the
    expression rows (their soft labels where the table has them); calm photos count as
    observations of the FAP tables' no-AU row (`calm_leak`) or, with `calm_in_em`, enter EM
    with Theta unknown.  Then the neutral calibration of the onsets."""
    thresholds, n_th = estimate_thresholds(data, start)
    f_max, n_fm = estimate_f_max(data, start)
    staged = start.replace(thresholds=thresholds, f_max=f_max)
    calm = np.array([lb == NEUTRAL for lb in data.labels], dtype=bool)
    calm_levels = staged.discretize_array(data.values[calm]) if calm_leak else None
    counts = {lb: sum(1 for x in data.labels if x == lb) for lb in (*EXPRESSIONS, NEUTRAL, None)}
    desc = ", ".join(f"{k or 'unlabelled'} {v}" for k, v in counts.items() if v)
    if not calm_in_em:
        data = data.subset(data.theta_index() >= 0)
    levels = staged.discretize_array(data.values)
    model, history = fit_cpts(levels, data.theta_index(), staged, strength=strength, iterations=iterations,
                              soft=data.soft, calm_levels=calm_levels)
    model = calibrate_neutral(model)
    prov = _provenance(start.provenance, f"{source_note} ({desc})", n_th, n_fm, history, strength,
                       soft=data.soft is not None, calm=int(calm.sum()) if calm_leak else 0)
    changes = {}
    if evidence_weight is not None:
        changes["evidence_weight"] = evidence_weight
        prov["evidence_weight"] = f"{evidence_weight:g}: " + (evidence_note or "given on the command line")
    model = model.replace(provenance=prov, **changes)
    report = {"rows": len(data), "thresholds_estimated": n_th, "f_max_estimated": n_fm,
              "iterations": len(history), "loglik": history}
    return model, report


def learn_generic(model: ExpressionModel, data: FapTable, prior: ExpressionModel, *, iterations: int = 100,
                  strength: float = PRIOR_STRENGTH, source_note: str = "the given data",
                  evidence_weight: float | None = None, evidence_note: str = "",
                  discriminative_alpha: float | None = DISCRIMINATIVE_ALPHA) -> ExpressionModel:
    """The generic FAP nodes (stills measured against the generic face, `protocol.model.structure`)
    learned on `data` measured that way, under `model`'s hidden layer (kept as it is): their
    cut points, then EM on their tables alone (Dirichlet prior from `prior`'s generic tables),
    calm photos on the no-AU rows as for the own ones; then (unless `discriminative_alpha` is
    None) those tables refined for the conditional likelihood of the labels, calm photos
    uniform, centred on the EM tables with that many pseudo-counts.

    Why discriminative here and not for the own nodes: against the generic face every measure
    also carries the person's resting offset, and EM spends the tables on describing that
    spread; fitted for telling the labels apart they gain 9-10 points held out within tcce_dev
    and yalefaces (CK+ loses 4.5), 0.2-2.3 on every set they did not see, and calm photos read
    calm; the same step on the own nodes gains 1.6 within tcce_dev and loses 2 on the sets it
    did not see (lab/model/README.md)."""
    thresholds, n_th = estimate_thresholds(data, model)
    staged = model.replace(generic_thresholds=thresholds)
    calm = np.array([lb == NEUTRAL for lb in data.labels], dtype=bool)
    calm_levels = staged.discretize_array(data.values[calm], "generic")
    expr = data.subset(data.theta_index() >= 0)
    levels = staged.discretize_array(expr.values, "generic")
    fitted, history = fit_cpts(levels, expr.theta_index(), staged, prior=prior, strength=strength,
                               iterations=iterations, soft=expr.soft, calm_levels=calm_levels,
                               evidence="generic", hidden=False)
    prov = dict(fitted.provenance)
    refined = ""
    if discriminative_alpha is not None:
        fitted = refine_on(fitted, data, alpha=discriminative_alpha, evidence="generic", hidden=False)
        refined = (f", then refined for the conditional log-likelihood of the labels (calm photos: uniform; "
                   f"L-BFGS, prior of {discriminative_alpha:g} pseudo-counts per row centred on the EM tables; "
                   "hidden layer fixed)")
    prov["generic_evidence"] = (
        f"GFAP nodes and generic_thresholds from {source_note} ({len(expr)} expression, {int(calm.sum())} calm "
        f"photos measured against the generic face): cut points as for the own FAPs ({n_th} estimated), EM "
        f"({len(history)} iterations) on the GFAP tables alone under the hidden layer above, Dirichlet prior "
        f"{strength:g} from the expert prior" + refined)
    changes = {}
    if evidence_weight is not None:
        changes["generic_evidence_weight"] = evidence_weight
        prov["generic_evidence_weight"] = f"{evidence_weight:g}: " + (evidence_note or "given")
    return fitted.replace(provenance=prov, **changes)


def _provenance(start: dict, source: str, n_th: int, n_fm: int, history: list[float], strength: float,
                soft: bool, calm: int) -> dict:
    prov = dict(start)
    prov["thresholds"] = (f"estimated from {source} for {n_th} of {len(MEASURE_KEYS)} FAPs: the pair of candidate "
                          f"cut points (quantiles {CUT_QUANTILES[0]:g}..{CUT_QUANTILES[-1]:g} step 0.05 of the "
                          f"expression frames' values, >= {MIN_CUT:g} FAPU) with the largest mutual information "
                          "between level and label (calm photos a seventh label); the rest kept from: "
                          + start.get("thresholds", "?"))
    prov["f_max"] = (f"estimated from {source}: q{F_MAX_QUANTILE:g} of each expression's values, clipped "
                     f"to [0, {F_MAX_CAP:g} x the largest Table VI value of the FAP's unit] "
                     f"({n_fm} FAP x expression cells); 41/42 and cells with < 3 values kept from the prior")
    note = (f"EM ({len(history)} iterations, log-likelihood {history[0]:.1f} -> {history[-1]:.1f}) on {source}, "
            + ("Theta weighted by the soft labels (observers' shares where given)" if soft else
               "Theta clamped to the label")
            + (f", {calm} calm photos counted on the FAP tables' no-AU rows" if calm else "")
            + f", Dirichlet prior of {strength:g} pseudo-counts per row from the starting model; "
              "structural zeros and FACS ORs fixed")
    prov["cpt.expression_au_layers"] = note + "; start: " + start.get("cpt.expression_au_layers", "?")
    prov["cpt.fap_layer"] = note + "; start: " + start.get("cpt.fap_layer", "?")
    return prov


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
