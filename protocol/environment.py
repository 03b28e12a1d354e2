"""NINEBYTE_* environment variables: the one rule by which a program takes a flag's default from
the environment (docker-compose.yml configures the services so).  A flag always wins."""

from __future__ import annotations

import os


def env_default(name: str, default=None):
    """The variable's text, or ``default`` when it is unset or empty (empty means "not set")."""
    value = os.environ.get(name)
    return default if value in (None, "") else value
