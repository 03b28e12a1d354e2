from analyzer.evaluation.experiments import Unavailable


def accuracy(ctx):
    raise Unavailable("not written yet")
