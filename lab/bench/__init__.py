"""Speed figures (``make bench``): ``python -m lab.bench.analyzer``, ``lab.bench.synthesizer``,
``lab.bench.model``; each prints its figures next to its target."""
