"""Evaluation: the paper's Section VII experiments and the MPEG-4 FAP-coding baselines.

``python -m lab.evaluation --out out/experiments`` writes ``report.md`` with its
figures (PNG) and tables, regenerated from the code on real data (``../shared/data``;
sections that need absent data say "not available: <reason>").

Baselines (direct FAP transmission, on (frames, 22) FAPU arrays, `fap_sequence`):
* `predictive` - MPEG-4 FBA predictive mode: quantize, predict, adaptive arithmetic coding;
* `dct` - MPEG-4 FBA DCT mode over 16-frame segments;
* `pca` - PCA intraframe coding (Tao et al.; Ahlberg & Li);
* `arithmetic` - the adaptive arithmetic coder they share (hand-written; see its docstring).
`system` puts this system (9-byte frame, static BN synthesis) beside them.
"""
