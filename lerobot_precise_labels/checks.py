"""Checks of config values, with one wording for every flag's error (imports nothing)."""

from __future__ import annotations


def require_at_least(flag: str, value, minimum) -> None:
    """Refuse ``value`` below ``minimum``, naming the flag (``--workers``, ``icp.max_iterations``)."""
    if value < minimum:
        raise ValueError(f"{flag} must be >= {minimum}, got {value}")
