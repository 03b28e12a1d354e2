"""``python -m lab.model.build``: regenerate the default model files.

Without arguments: the expert prior (`lab.model.prior`). With ``--csv`` (and the
labelling options of `lab.model.learn`): the expert prior refined by learning from
that data, written as the default model. With ``--sequence-labels`` (ckplus_dev's
sequences/labels.tsv) the transition and the synthesis gains are then learned from those
sequences (`lab.model.dynamics`): do pass it, or the model keeps the prior's transition and
the paper's Eq. 11 calibration.
"""

from __future__ import annotations

import argparse
import logging
import sys

from protocol.model.model import DEFAULT_DIR
from lab.model.prior import expert_model


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lab.model.build", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(DEFAULT_DIR), help="directory for the model pair (default: the package)")
    parser.add_argument("--csv", action="append", default=[], help="labelled FAP CSV to learn from (repeatable)")
    parser.add_argument("--labels", help="labels TSV to join (see lab.model.learn)")
    parser.add_argument("--label-column", help="label column in the CSV")
    parser.add_argument("--evidence-weight", type=float, help="likelihood tempering, as printed by lab.model.evaluate")
    parser.add_argument("--evidence-note", help="how the evidence weight was chosen (provenance)")
    parser.add_argument("--sequence-labels", help="labels.tsv of expression sequences (CK+): learn the "
                                                  "transition and synthesis gains from them (lab.model.dynamics)")
    parser.add_argument("--sequence-cache", default="out/sequences", help="analyzer CSVs of the sequences")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if args.csv:
        from lab.model import learn
        extra = ["--out", args.out] + [a for c in args.csv for a in ("--csv", c)]
        extra += ["--labels", args.labels] if args.labels else []
        extra += ["--label-column", args.label_column] if args.label_column else []
        extra += ["--evidence-weight", str(args.evidence_weight)] if args.evidence_weight is not None else []
        extra += ["--evidence-note", args.evidence_note] if args.evidence_note else []
        status = learn.main(extra)
        if status != 0 or not args.sequence_labels:
            return status
    else:
        model = expert_model()
        bif, js = model.save(args.out)
        print(f"wrote {bif} and {js} (expert prior); fingerprint {model.fingerprint.hex()}")
        if not args.sequence_labels:
            return 0
    from lab.model import dynamics

    return dynamics.main(["--labels", args.sequence_labels, "--model", args.out, "--out", args.out,
                          "--cache", args.sequence_cache])


if __name__ == "__main__":
    sys.exit(main())
