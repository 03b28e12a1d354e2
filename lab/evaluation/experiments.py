"""The paper's Section VII experiments, and the bit-rate comparison, regenerated from the code.

Each experiment is a function ``(ctx) -> Section`` in a module of its own (`course`, `missing`,
`expression_fidelity`, `tolerance`, `accuracy`, `bitrate`, `fap_fidelity_report`, `temporal_report`,
`residual_report`); `run_all`
catches what one of them cannot do (no data, a part of the system not there yet) and reports it
as a "not available: <reason>" line, so the report always gets written.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

from lab.evaluation.bitrate import bitrate_section
from lab.evaluation.clips import ClipUnavailable
from lab.evaluation.context import Context, Unavailable
from lab.evaluation.course import temporal_course
from lab.evaluation.expression_fidelity import fidelity_section
from lab.evaluation.missing import missing_features
from lab.evaluation.report import Section
from lab.evaluation.system import ModelUnavailable
from lab.shared_data import shared_data_root

log = logging.getLogger(__name__)


def tolerance_section(ctx: Context) -> Section:
    from lab.evaluation.tolerance import tolerance

    return tolerance(ctx)


def accuracy_section(ctx: Context) -> Section:
    from lab.evaluation.accuracy import accuracy

    return accuracy(ctx)


def fap_fidelity_section(ctx: Context) -> Section:
    from lab.evaluation.fap_fidelity_report import fap_fidelity_section as section

    return section(ctx)


def temporal_section(ctx: Context) -> Section:
    from lab.evaluation.temporal_report import temporal_section as section

    return section(ctx)


def residual_section(ctx: Context) -> Section:
    from lab.evaluation.residual_report import residual_section as section

    return section(ctx)


EXPERIMENTS: tuple[tuple[str, Callable[[Context], Section]], ...] = (
    ("1. Temporal course of expressions (Figs. 13, 15, 16, 17, 20, 21)", temporal_course),
    ("2. Missing features (Fig. 14)", missing_features),
    ("3. Fidelity of the reconstructed expression (Fig. 23)", fidelity_section),
    ("4. Tolerance to FAP measurement errors (Fig. 24)", tolerance_section),
    ("5. Accuracy on real faces, held out: per dataset (issue 10)", accuracy_section),
    ("6. Bit rate and delay against MPEG-4 FAP coding", bitrate_section),
    ("7. FAP fidelity: measured vs rebuilt FAPs", fap_fidelity_section),
    ("8. Time course: CK+ sequences and video_dev dynamics (Figs. 13, 15)", temporal_section),
    ("9. The residual layer: jaw, lids and gaze (issue 11)", residual_section),
)


def run_all(ctx: Context, only: tuple[str, ...] = ()) -> list[Section]:
    sections = []
    for title, fn in EXPERIMENTS:
        if only and not any(title.startswith(o) for o in only):
            continue
        t0 = time.perf_counter()
        try:
            section = fn(ctx)
        except (Unavailable, ModelUnavailable, ClipUnavailable) as exc:
            section = Section(title)
            section.unavailable(str(exc))
        except Exception as exc:  # one broken part must not take the whole report down
            log.exception("%s failed", title)
            section = Section(title)
            section.unavailable(f"{type(exc).__name__}: {exc}")
        log.info("%s: %.1f s", title, time.perf_counter() - t0)
        sections.append(section)
    return sections


def data_note() -> str:
    root = shared_data_root()
    return f"real data: {root}" if root else "real data: ../shared/data is absent (only the demo clip is used)"
