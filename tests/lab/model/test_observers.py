"""lab.model.observers: one observer's expected score against the majority label, on shares whose answer is known."""

import numpy as np

from lab.model.data import FapTable
from lab.model.observers import format_agreement, majority_share


def table(labels, soft):
    n = len(labels)
    return FapTable(np.zeros((n, 1)), labels, ["p"] * n, [f"{i}.jpg" for i in range(n)],
                    None if soft is None else np.array(soft, float))


def test_the_share_naming_the_label_counted_over_expression_rows_with_shares():
    t = table(["happiness", "anger", "neutral", "anger"],
              [[80, 10, 10, 0, 0, 0], [0, 20, 50, 30, 0, 0], [0] * 6, [0] * 6])
    y, share = majority_share(t)
    assert y.tolist() == [0, 2]  # the calm photo and the anger photo without shares are left out
    np.testing.assert_allclose(share, [0.8, 0.5])
    assert format_agreement("t", t).startswith("t: 65.0% of 2 photos | happiness 80.0% (1)  anger 50.0% (1)")


def test_a_table_without_shares_has_no_rows():
    y, share = majority_share(table(["happiness"], None))
    assert len(y) == len(share) == 0
