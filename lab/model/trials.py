"""Recipes measured and not adopted, re-runnable: ``python -m lab.model.trials TRIAL [--only ROW ...]``.

Each prints the held-out rows of `lab.model.evaluate --all` (same plan, same folds) for a
variant of the build's recipe (`lab.model.build.fit_model`); lab/model/README.md gives the
figures and why the variant was left out.

* ``own-discriminative``: the own FAP nodes and the hidden layer refined for the conditional
  likelihood of the labels after EM (`lab.model.discriminative.refine`), as the generic nodes
  are in the build.
* ``generic-em``: the generic FAP nodes by EM alone, without their discriminative refinement, and
  read alone (what shipped at 8917cbf).
* ``generic-nodes-alone``: generic-measured stills read by the generic FAP nodes alone, without the
  second reading by the own nodes on their estimated own-neutral FAPs (`lab.model.own_estimate`;
  what shipped at 0c90591: the "before" of the generic rows).
* ``own-estimate-alone``: generic-measured stills read by the own nodes on their estimated
  own-neutral FAPs alone (the generic FAP nodes' tables made uniform, so their reading is a constant).
* ``own-estimate-hard``: the estimated own-neutral FAPs read as hard levels (one level each) instead
  of soft evidence under the estimate's error.
* ``no-opposites``: the opposite-direction measures (5_, 19_, 31_, ...) left unobserved, so each
  measured distance is one observation instead of two dependent ones.
* ``generic-bn-alone``: generic-measured stills read by the BN's two readings alone (the generic
  nodes and the own nodes on the own-neutral estimate), without the generic stills' direct reading
  and its calm gate (`lab.model.direct_reading`; what shipped at 10514c9: the "before" of the
  generic rows in this revision).  ``own-estimate-alone`` and ``own-estimate-hard`` are without it
  too, as they were measured.
* ``no-extras``: the photos' extra measures (`protocol.facs.EXTRA_MEASURES`: the inner lip and more)
  dropped, so the own stills' direct reading reads their FAPs alone (what shipped at 3f2cb1b: the
  "before" of the own rows in this revision).
* ``generic-extras``: the generic stills' direct reading also reads the extra measures (taken against
  the generic face), between the FAPs and the blendshapes, as the own one does.
* ``mirror``: every photo and calm photo read twice, as it is and mirrored, the two readings
  averaged (``python -m analyzer --stills --mirror``, `analyzer.mirror`).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace

import numpy as np

from lab.model.build import ITERATIONS
from lab.model.direct_reading import learn_generic_direct_reading
from lab.model.discriminative import ALPHA
from lab.model.heldout import concat
from lab.model.learn import PRIOR_STRENGTH
from protocol.model.own_estimate import OwnFapEstimate
from protocol.model.structure import GENERIC_FAP_NODES, MEASURE_KEYS

# trial -> the build recipe's switches (`lab.model.build.fit_model`)
RECIPES = {"own-discriminative": {"own_alpha": ALPHA}, "generic-em": {"generic_alpha": None, "own_estimate": False},
           "generic-nodes-alone": {"own_estimate": False}}


def _without_opposites(labelled):
    drop = [j for j, k in enumerate(MEASURE_KEYS) if k.endswith("_")]
    values = labelled.table.values.copy()
    values[:, drop] = np.nan
    return replace(labelled, table=replace(labelled.table, values=values))


def _without_extras(labelled):
    return replace(labelled, table=replace(labelled.table, extras=None))


TRANSFORMS = {"no-opposites": _without_opposites, "no-extras": _without_extras}
MEASUREMENTS = {"mirror": ("--mirror",)}  # trial -> the analyzer's flags for the photos


def _own_estimate_alone(fit):
    def alone(own, generic):
        model = fit(own, generic)
        cpts = {n: (np.full_like(t, 1.0 / t.shape[1]) if n in GENERIC_FAP_NODES else t) for n, t in model.cpts.items()}
        return model.replace(cpts=cpts, generic_direct_reading=None)
    return alone


def _own_estimate_hard(fit):
    def hard(own, generic):
        model = fit(own, generic)
        e = model.own_estimate  # an error of 1e-9 FAPU: all of a FAP's weight on the estimate's level
        return model.replace(own_estimate=OwnFapEstimate(e.blendshapes, e.mean, e.scale, e.weights, e.bias,
                                                         np.full_like(e.error_sd, 1e-9), e.doc),
                             generic_direct_reading=None)
    return hard


def _generic_bn_alone(fit):
    def bn_alone(own, generic):
        return fit(own, generic).replace(generic_direct_reading=None)
    return bn_alone


def _generic_extras(fit):
    def with_extras(own, generic):
        model = fit(own, generic)
        if not generic:
            return model
        reading = learn_generic_direct_reading(concat(generic), model.generic_direct_reading.exponent, extras=True)
        return model.replace(generic_direct_reading=reading)
    return with_extras


VARIANTS = {"own-estimate-alone": _own_estimate_alone, "own-estimate-hard": _own_estimate_hard,
            "generic-bn-alone": _generic_bn_alone, "generic-extras": _generic_extras}


def main(argv: list[str] | None = None) -> int:
    from lab.model.heldout import main_all, recipe

    ap = argparse.ArgumentParser(prog="python -m lab.model.trials", description=__doc__.splitlines()[0])
    ap.add_argument("trial", choices=(*RECIPES, *VARIANTS, *TRANSFORMS, *MEASUREMENTS))
    ap.add_argument("--only", nargs="*", default=(), help="only the rows whose name contains one of these")
    ap.add_argument("--cache", default="out/model_cache")
    args = ap.parse_args(argv)
    if args.trial in RECIPES:
        fit = recipe(PRIOR_STRENGTH, ITERATIONS, **RECIPES[args.trial])
        return main_all(args.cache, PRIOR_STRENGTH, ITERATIONS, tuple(args.only), fit=fit)
    if args.trial in VARIANTS:
        fit = VARIANTS[args.trial](recipe(PRIOR_STRENGTH, ITERATIONS))
        return main_all(args.cache, PRIOR_STRENGTH, ITERATIONS, tuple(args.only), fit=fit)
    if args.trial in MEASUREMENTS:
        return main_all(args.cache, PRIOR_STRENGTH, ITERATIONS, tuple(args.only), flags=MEASUREMENTS[args.trial])
    return main_all(args.cache, PRIOR_STRENGTH, ITERATIONS, tuple(args.only), transform=TRANSFORMS[args.trial])


if __name__ == "__main__":
    sys.exit(main())
