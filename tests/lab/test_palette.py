"""One palette for the lab's pictures: every expression has a colour, the same in hex and in BGR."""

from lab.palette import EXPRESSION_COLOURS, bgr
from protocol.vocabulary import EXPRESSIONS


def test_every_expression_has_its_own_colour():
    assert list(EXPRESSION_COLOURS) == list(EXPRESSIONS)
    assert len(set(EXPRESSION_COLOURS.values())) == len(EXPRESSIONS)


def test_bgr_is_the_hex_colour_reversed():
    assert EXPRESSION_COLOURS["anger"] == "#d62728"
    assert bgr("anger") == (0x28, 0x27, 0xD6)
