from analyzer.evaluation.experiments import Unavailable


def tolerance(ctx):
    raise Unavailable("not written yet")
