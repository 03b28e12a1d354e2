"""NINEBYTE_* variables as flag defaults: set means its text, unset or empty means the default."""

from protocol.environment import env_default


def test_env_default(monkeypatch):
    monkeypatch.delenv("NINEBYTE_TEST_VALUE", raising=False)
    assert env_default("NINEBYTE_TEST_VALUE", "fallback") == "fallback"
    monkeypatch.setenv("NINEBYTE_TEST_VALUE", "")
    assert env_default("NINEBYTE_TEST_VALUE", "fallback") == "fallback"
    assert env_default("NINEBYTE_TEST_VALUE") is None
    monkeypatch.setenv("NINEBYTE_TEST_VALUE", "0")
    assert env_default("NINEBYTE_TEST_VALUE", "fallback") == "0"  # a set "0" is a value, not "unset"
