"""Speed figures (``make bench``): ``python -m lab.bench.analyzer``, ``lab.bench.landmarker``,
``lab.bench.synthesizer`` (with `synthesizer_live`), ``lab.bench.model``, ``lab.bench.web_viewers``,
``lab.bench.broker``; each prints its figures next to its target (`thread_cpu`: CPU time per
thread; `thread_trials`: the analyzer's thread-placement trials, research)."""
