"""HOST:PORT, one rule for --connect and --listen."""

import pytest

from protocol.address import parse_host_port


def test_host_port_forms():
    assert parse_host_port("127.0.0.1:9000") == ("127.0.0.1", 9000)
    assert parse_host_port(":9000") == ("127.0.0.1", 9000)
    assert parse_host_port("9000") == ("127.0.0.1", 9000)
    assert parse_host_port("[::1]:9000") == ("::1", 9000)
    assert parse_host_port("synthesizer:9999") == ("synthesizer", 9999)


@pytest.mark.parametrize("text", ["localhost", "host:", "host:port", "host:0", "host:65536", "host:-1",
                                  "host:9 000", "host:²", ""])
def test_bad_addresses_are_refused(text):
    with pytest.raises(ValueError, match="HOST:PORT"):
        parse_host_port(text)


def test_a_listen_address_may_ask_for_any_free_port():
    assert parse_host_port("127.0.0.1:0", any_port=True) == ("127.0.0.1", 0)
    with pytest.raises(ValueError):
        parse_host_port("127.0.0.1:65536", any_port=True)
