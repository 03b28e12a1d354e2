"""`ExpressionModel`: the coupled model both ends load (structure, CPTs, thresholds, f_max).

A model is two files side by side (three with a residual basis):

* ``expression_model.bif`` - the static BN of Fig. 8 (structure + every CPT), standard BIF
  (pyAgrum ``gum.loadBN``, pgmpy ``BIFReader``);
* ``expression_model.json`` - what BIF cannot hold: the low/middle/high cut points per FAP
  (in FAPU), f_max per FAP per expression (Eq. 11, FAPU), the DBN transition
  P(Theta_t | Theta_t-1) (`protocol.model.transition`), the synthesis gain per FAP measure
  (Eq. 11's calibration, `protocol.model.synthesis`; absent: derived from f_max), the generic
  stills' own-neutral estimate and the direct readings of stills measured against the person's calm
  photo and against the generic face (`protocol.model.own_estimate`, `protocol.model.direct_reading`;
  absent: not read so), and a provenance note per group of numbers;
* ``residual_basis.json`` (optional) - the learned part of the residual layer
  (`protocol.model.residual`); a model without it still serves 9-byte and layered sessions
  (the layer's components are then never sent).

Fingerprint (32 bytes, carried opaquely in the session header) =
``sha256(canonical BIF bytes + b"\\n" + canonical JSON bytes)``, followed by
``b"\\n" + canonical residual JSON`` when the model has a residual basis, where the canonical BIF is
the text our writer (`protocol.model.bif.write_bif`) produces for the loaded tables and the
canonical JSON is ``json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True)``.
Both are recomputed from the loaded numbers, so re-indenting the JSON file does not change
the fingerprint but any changed number does.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from functools import cached_property
from pathlib import Path

import numpy as np

from protocol.facs import MEASURES
from protocol.model.arrays import keyed_vector
from protocol.model.bif import quantize_rows, read_bif, write_bif
from protocol.model.compiled import CompiledModel
from protocol.model.direct_reading import DirectReading, mixed_with_uniform
from protocol.model.own_estimate import OwnFapEstimate
from protocol.model.residual import ResidualBasis, ResidualError
from protocol.model.structure import FAP_NODES, LEVELS, MEASURE_KEYS, NODES
from protocol.model.transition import DEFAULT_FPS, Transition
from protocol.vocabulary import EXPRESSIONS

FORMAT = "ninebyte-expression-model"
VERSION = 1
NETWORK_NAME = "ninebyte_expression_model"
DEFAULT_DIR = Path(__file__).parent
BIF_NAME = "expression_model.bif"
JSON_NAME = "expression_model.json"
RESIDUAL_NAME = "residual_basis.json"


class ModelError(ValueError):
    """A model file is missing, malformed or inconsistent (one-line message)."""


class ExpressionModel:
    """Immutable model. ``cpts[name]`` is (parent configs, states), first parent slowest."""

    def __init__(self, cpts: Mapping[str, np.ndarray], thresholds: Mapping[str, tuple[float, float]],
                 f_max: Mapping[str, Mapping[str, float]], stay: float,
                 provenance: Mapping[str, str], evidence_weight: float = 1.0,
                 transition_fps: float = DEFAULT_FPS, frame_evidence_weight: float | None = None,
                 synthesis_gain: Mapping[str, float] | None = None,
                 residual: ResidualBasis | None = None,
                 generic_thresholds: Mapping[str, tuple[float, float]] | None = None,
                 generic_evidence_weight: float | None = None,
                 own_estimate: OwnFapEstimate | None = None, direct_reading: DirectReading | None = None,
                 generic_direct_reading: DirectReading | None = None):
        missing = set(NODES) - set(cpts)
        if missing:
            raise ModelError(f"no CPT for {sorted(missing)}")
        self.cpts: dict[str, np.ndarray] = {}
        for name, node in NODES.items():
            table = np.asarray(cpts[name], dtype=np.float64)
            rows = int(np.prod([len(NODES[p].states) for p in node.parents]))
            if table.shape != (rows, len(node.states)):
                raise ModelError(f"CPT {name}: shape {table.shape}, expected {(rows, len(node.states))}")
            # Quantised exactly as the BIF stores it, so memory and file agree bit for bit.
            self.cpts[name] = quantize_rows(table)
            self.cpts[name].setflags(write=False)
        self.thresholds = _cut_points(thresholds)  # (n_fap, 2): low|middle and middle|high cut points, FAPU
        # the same for FAPs measured against the generic face (the GFAP nodes); None: as own
        self.generic_thresholds = self.thresholds if generic_thresholds is None else _cut_points(generic_thresholds)
        if set(f_max) != set(EXPRESSIONS) or any(set(f_max[e]) != set(MEASURE_KEYS) for e in EXPRESSIONS):
            raise ModelError("f_max must give every FAP measure for every expression")
        fm = np.array([[float(f_max[e][k]) for k in MEASURE_KEYS] for e in EXPRESSIONS])
        if not np.all(np.isfinite(fm)) or np.any(fm < 0):
            raise ModelError("f_max values must be finite and >= 0")
        self.f_max = fm  # (6, n_fap), FAPU
        self.f_max.setflags(write=False)
        try:
            self.transition = Transition(float(stay), float(transition_fps), frame_evidence_weight)
        except ValueError as exc:
            raise ModelError(str(exc)) from None
        self.stay = self.transition.stay
        if not 0.0 < float(evidence_weight) <= 1.0:
            raise ModelError("evidence weight must be in (0, 1]")
        self.evidence_weight = float(evidence_weight)
        if generic_evidence_weight is not None and not 0.0 < float(generic_evidence_weight) <= 1.0:
            raise ModelError("generic evidence weight must be in (0, 1]")
        # a still measured against the generic face: its own tempering (None: as own)
        self.generic_evidence_weight = None if generic_evidence_weight is None else float(generic_evidence_weight)
        self.synthesis_gain = _gains(synthesis_gain)  # (n_fap,) FAPU per unit of P(X = true) above neutral
        self.provenance = dict(provenance)
        self.residual = _optional(residual, ResidualBasis, "residual")
        # generic-measured stills: their FAPs against the person's calm face, estimated (None: not read so)
        self.own_estimate = _optional(own_estimate, OwnFapEstimate, "own_estimate")
        # stills measured against the calm photo / the generic face: a second reading, straight from
        # the measurements (None: the BN alone)
        self.direct_reading = _optional(direct_reading, DirectReading, "direct_reading")
        self.generic_direct_reading = _generic_reading(generic_direct_reading, self.own_estimate)

    # ---- vocabulary -------------------------------------------------------------------
    measure_keys: tuple[str, ...] = MEASURE_KEYS
    expressions: tuple[str, ...] = EXPRESSIONS
    levels: tuple[str, ...] = LEVELS

    # ---- files ------------------------------------------------------------------------
    def bif_text(self) -> str:
        return write_bif(NETWORK_NAME, NODES, self.cpts)

    def json_object(self) -> dict:
        return {
            "format": FORMAT,
            "version": VERSION,
            "expressions": list(EXPRESSIONS),
            "levels": list(LEVELS),
            "thresholds": _cut_points_json(self.thresholds),
            "generic_thresholds": _cut_points_json(self.generic_thresholds),
            "f_max": {e: {k: float(v) for k, v in zip(MEASURE_KEYS, row)} for e, row in zip(EXPRESSIONS, self.f_max)},
            "transition": self.transition.json_object(),
            "evidence": {
                "weight": self.evidence_weight,
                "doc": "The filter weighs each frame's likelihood as P(e_t | Theta_t) ** weight (likelihood "
                       "tempering): the FAP nodes are treated as independent given the AUs, but left/right "
                       "pairs and a FAP and its opposite variant measure nearly the same motion, so the plain "
                       "product counts evidence several times and is overconfident. weight = 1 is the plain "
                       "BN posterior; the arg max of a still does not depend on it. generic_weight: the same "
                       "for a still measured against the generic face (its GFAP nodes; absent: weight).",
            } | ({} if self.generic_evidence_weight is None else {"generic_weight": self.generic_evidence_weight}),
            "provenance": dict(sorted(self.provenance.items())),
        } | ({} if self.own_estimate is None else {"own_estimate": self.own_estimate.json_object()}) | (
            {} if self.direct_reading is None else {"direct_reading": self.direct_reading.json_object()}) | (
            {} if self.generic_direct_reading is None else {
                "generic_direct_reading": self.generic_direct_reading.json_object()}) | (
            {} if self.synthesis_gain is None else {"synthesis": {
            "map": "calibrated_linear",
            "gain": {k: float(g) for k, g in zip(MEASURE_KEYS, self.synthesis_gain)},
            "doc": "Eq. 11 with one calibrated ratio per FAP measure: amplitude = gain * (P(X = true | "
                   "received Theta) - P(X = true | uniform Theta)), signed FAP = amplitude(k) - "
                   "amplitude(k_); see protocol.model.synthesis.",
        }})

    def canonical_json(self) -> bytes:
        return json.dumps(self.json_object(), sort_keys=True, separators=(",", ":"),
                          ensure_ascii=True, allow_nan=False).encode("ascii")

    @cached_property
    def fingerprint(self) -> bytes:
        """sha256 over canonical BIF bytes + b"\\n" + canonical JSON bytes (32 bytes)."""
        data = self.bif_text().encode("ascii") + b"\n" + self.canonical_json()
        if self.residual is not None:
            data += b"\n" + self.residual.canonical_json()
        return hashlib.sha256(data).digest()

    def save(self, directory: str | Path) -> tuple[Path, Path]:
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        bif, js = directory / BIF_NAME, directory / JSON_NAME
        bif.write_text(self.bif_text(), encoding="ascii")
        js.write_text(json.dumps(self.json_object(), sort_keys=True, indent=1) + "\n", encoding="ascii")
        if self.residual is not None:
            (directory / RESIDUAL_NAME).write_text(
                json.dumps(self.residual.json_object(), sort_keys=True, indent=1) + "\n", encoding="ascii")
        return bif, js

    @classmethod
    def load(cls, directory: str | Path = DEFAULT_DIR) -> ExpressionModel:
        directory = Path(directory)
        bif, js = directory / BIF_NAME, directory / JSON_NAME
        try:
            states, parents, cpts = read_bif(bif.read_text(encoding="ascii"))
            meta = json.loads(js.read_text(encoding="ascii"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, ValueError) as exc:
            raise ModelError(f"cannot read model in {directory}: {exc}") from None
        for name, node in NODES.items():
            if states.get(name) != node.states or parents.get(name) != node.parents:
                raise ModelError(f"{bif}: node {name} differs from the model structure")
        if meta.get("format") != FORMAT or meta.get("version") != VERSION:
            raise ModelError(f"{js}: not a {FORMAT} v{VERSION} file")
        residual = _load_residual(directory / RESIDUAL_NAME)
        try:
            transition = Transition.from_json(meta["transition"])
            return cls(cpts={n: cpts[n] for n in NODES},
                       thresholds={k: (v["low_middle"], v["middle_high"]) for k, v in meta["thresholds"].items()},
                       f_max=meta["f_max"], stay=transition.stay, provenance=meta["provenance"],
                       evidence_weight=meta.get("evidence", {}).get("weight", 1.0),
                       transition_fps=transition.fps, frame_evidence_weight=transition.evidence_weight,
                       synthesis_gain=meta["synthesis"]["gain"] if "synthesis" in meta else None,
                       residual=residual,
                       generic_thresholds={k: (v["low_middle"], v["middle_high"])
                                           for k, v in meta.get("generic_thresholds", meta["thresholds"]).items()},
                       generic_evidence_weight=meta.get("evidence", {}).get("generic_weight"),
                       own_estimate=(OwnFapEstimate.from_json(meta["own_estimate"]) if "own_estimate" in meta
                                     else None),
                       direct_reading=_reading(meta, "direct_reading"),
                       generic_direct_reading=_reading(meta, "generic_direct_reading"))
        except ValueError as exc:  # OwnEstimateError and DirectReadingError among them
            raise ModelError(f"{js}: {exc}") from None
        except (KeyError, TypeError) as exc:
            raise ModelError(f"{js}: missing field {exc}") from None

    def replace(self, **changes) -> ExpressionModel:
        """A copy with some of cpts / thresholds / f_max / stay / provenance / evidence_weight /
        transition_fps / frame_evidence_weight / synthesis_gain replaced."""
        args = dict(cpts=self.cpts, thresholds=dict(zip(MEASURE_KEYS, map(tuple, self.thresholds))),
                    f_max={e: dict(zip(MEASURE_KEYS, row)) for e, row in zip(EXPRESSIONS, self.f_max)},
                    stay=self.stay, provenance=self.provenance, evidence_weight=self.evidence_weight,
                    transition_fps=self.transition.fps, frame_evidence_weight=self.transition.evidence_weight,
                    synthesis_gain=(None if self.synthesis_gain is None
                                    else dict(zip(MEASURE_KEYS, self.synthesis_gain.tolist()))),
                    residual=self.residual,
                    generic_thresholds=(None if self.generic_thresholds is self.thresholds
                                        else dict(zip(MEASURE_KEYS, map(tuple, self.generic_thresholds)))),
                    generic_evidence_weight=self.generic_evidence_weight, own_estimate=self.own_estimate,
                    direct_reading=self.direct_reading, generic_direct_reading=self.generic_direct_reading)
        if "cpts" in changes and "synthesis_gain" not in changes:
            # Learned gains calibrate these CPTs' FAP intensities; new CPTs need them refitted
            # (lab.model.dynamics), so until then the synthesis falls back to Eq. 11's own calibration.
            args["synthesis_gain"] = None
            args["provenance"] = {k: v for k, v in args["provenance"].items() if k != "synthesis"}
        args.update(changes)
        return ExpressionModel(**args)

    # ---- inference helpers ------------------------------------------------------------
    @cached_property
    def compiled(self) -> CompiledModel:
        return CompiledModel(self.cpts)

    def transition_matrix(self, dt_s: float | None = None) -> np.ndarray:
        """(6, 6) P(Theta_t = column | Theta_t-1 = row) over dt_s seconds (default: one frame
        at the transition's fps)."""
        n = len(EXPRESSIONS)
        s = self.transition.stay_over(1.0 / self.transition.fps if dt_s is None else dt_s)
        return s * np.eye(n) + (1.0 - s) / n

    def predict(self, p: np.ndarray, dt_s: float | None = None) -> np.ndarray:
        """One transition step of a distribution (the prior of the next frame)."""
        return p @ self.transition_matrix(dt_s)

    def values_vector(self, values: Mapping[str, float | None]) -> np.ndarray:
        """FAP quantities keyed by MEASURES key -> (n_fap,) floats, NaN = unobserved."""
        return keyed_vector(values, MEASURE_KEYS, "FAP measure", "protocol.facs.MEASURES")

    def discretize_array(self, x: np.ndarray, evidence: str = "own") -> np.ndarray:
        """(..., n_fap) FAPU values (NaN = unobserved) -> int8 levels 0 low / 1 middle / 2 high, -1
        unobserved, with the cut points of `evidence` ("own", "generic": what x was measured against)."""
        th = self.thresholds if evidence == "own" else self.generic_thresholds
        x = np.asarray(x, dtype=np.float64)
        lv = (x >= th[:, 0]).astype(np.int8) + (x >= th[:, 1]).astype(np.int8)
        return np.where(np.isnan(x), np.int8(-1), lv).astype(np.int8)

    def discretize(self, values: Mapping[str, float | None], evidence: str = "own") -> np.ndarray:
        """Levels (n_fap,) int8 in `measure_keys` order; absent / None / NaN -> -1 (unobserved)."""
        return self.discretize_array(self.values_vector(values), evidence)

    def likelihood_many(self, values: np.ndarray, evidence: str = "own",
                        blendshapes: np.ndarray | None = None) -> np.ndarray:
        """(n, 6) P(e | Theta) of (n, n_fap) FAPU values measured against `evidence`.  A generic-measured
        frame with the blendshape scores `own_estimate` reads ((n, k) in its order) is read twice and the
        two likelihoods multiplied: by the generic FAP nodes, and by the own nodes on its FAPs as
        estimated against the person's calm face, soft evidence under the estimate's error
        (`protocol.model.own_estimate`).  Why both: the
        generic nodes learned what resting offsets look like (calm faces read calm), the own nodes
        what motions look like; each alone reads these stills worse (lab/model/README.md)."""
        compiled = self.compiled
        lik = compiled.likelihood_many(self.discretize_array(values, evidence), evidence)
        if evidence == "generic" and self.own_estimate is not None and blendshapes is not None:
            q = self.own_estimate.level_weights(values, blendshapes, self.thresholds)
            lik = lik * compiled.soft_likelihood_many(q, "own")
        return lik

    def still_likelihood_many(self, values: np.ndarray, evidence: str = "own",
                              blendshapes: np.ndarray | None = None, extras: np.ndarray | None = None) -> np.ndarray:
        """(n, 6) what each still says of Theta, up to a factor per row: the BN's likelihood
        (`likelihood_many`) tempered by the still weight, times the direct reading of `evidence` **
        its exponent (`protocol.model.direct_reading`); a reading with a calm class (the generic
        stills') then mixes in the uniform by the still's calm probability c: P = c * uniform +
        (1 - c) * P(Theta | an expression is shown) under a uniform prior (calm is uniform Theta on
        the wire).  ``blendshapes``: in `own_estimate`'s order, as `likelihood_many` reads them;
        ``extras``: (n, len(EXTRA_KEYS)) the measures only the reading reads (None: not measured)."""
        lik = self.likelihood_many(values, evidence, blendshapes)
        top = lik.max(axis=1, keepdims=True)
        lik = (lik / np.where(top > 0, top, 1.0)) ** self.still_weight(evidence)
        reading = self.direct_reading_for(evidence)
        if reading is None:
            return lik
        evidence_of, calm = reading.read(values, blendshapes, extras)
        lp = reading.exponent * evidence_of
        lik = lik * np.exp(lp - lp.max(axis=1, keepdims=True))
        return lik if calm is None else mixed_with_uniform(lik / lik.sum(axis=1, keepdims=True), calm)

    def direct_reading_for(self, evidence: str = "own") -> DirectReading | None:
        """The direct reading of stills measured against `evidence` (None: read by the BN alone)."""
        return self.direct_reading if evidence == "own" else self.generic_direct_reading

    def still_weight(self, evidence: str = "own") -> float:
        """The tempering of a still's likelihood measured against `evidence`."""
        if evidence == "generic" and self.generic_evidence_weight is not None:
            return self.generic_evidence_weight
        return self.evidence_weight


def _gains(gains: Mapping[str, float] | None) -> np.ndarray | None:
    if gains is None:
        return None
    if set(gains) != set(MEASURE_KEYS):
        raise ModelError("synthesis gains must give every FAP measure")
    g = np.array([float(gains[k]) for k in MEASURE_KEYS])
    if not np.all(np.isfinite(g)) or np.any(g < 0):
        raise ModelError("synthesis gains must be finite and >= 0")
    g.setflags(write=False)
    return g


def _reading(meta: Mapping, name: str) -> DirectReading | None:
    return DirectReading.from_json(meta[name]) if name in meta else None


def _generic_reading(reading: DirectReading | None, estimate: OwnFapEstimate | None) -> DirectReading | None:
    """The generic stills' direct reading; it reads the blendshape scores the own estimate reads, in
    its order (`still_likelihood_many` is handed one array of them)."""
    reading = _optional(reading, DirectReading, "generic_direct_reading")
    if reading is not None and reading.blendshapes and (
            estimate is None or reading.blendshapes != estimate.blendshapes):
        raise ModelError("generic_direct_reading must read the own estimate's blendshapes, in its order")
    return reading


def _optional(part, cls: type, name: str):
    if part is not None and not isinstance(part, cls):
        raise ModelError(f"{name} must be a {cls.__module__}.{cls.__name__} or None")
    return part


def _cut_points(thresholds: Mapping[str, tuple[float, float]]) -> np.ndarray:
    if set(thresholds) != set(MEASURE_KEYS):
        raise ModelError("thresholds must list every FAP measure")
    th = np.array([[float(thresholds[k][0]), float(thresholds[k][1])] for k in MEASURE_KEYS])
    if not np.all(np.isfinite(th)) or np.any(th[:, 0] > th[:, 1]):
        raise ModelError("every threshold pair must be finite with low_middle <= middle_high")
    th.setflags(write=False)
    return th


def _cut_points_json(th: np.ndarray) -> dict:
    return {k: {"fapu": MEASURES[k].fapu, "low_middle": float(t[0]), "middle_high": float(t[1])}
            for k, t in zip(MEASURE_KEYS, th)}


def _load_residual(path: Path) -> ResidualBasis | None:
    if not path.is_file():
        return None
    try:
        return ResidualBasis.from_json(json.loads(path.read_text(encoding="ascii")), str(path))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ModelError(f"cannot read {path}: {exc}") from None
    except ResidualError as exc:
        raise ModelError(str(exc)) from None


def load_default_model() -> ExpressionModel:
    """The committed model (protocol/model/expression_model.{bif,json})."""
    return ExpressionModel.load(DEFAULT_DIR)
