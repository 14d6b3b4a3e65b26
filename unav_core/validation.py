"""One way every config checks its fields: :func:`check_fields`, called from ``__post_init__``.

The error names the config and the field, says what is allowed and what was given, so a bad
value from a notebook parameter, an override (``--set ppo.learning_rate=-1``) or a test fails
at construction with one clear message.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable, Mapping
from typing import Any


def check_fields(config: Any, *, positive: Iterable[str] = (), non_negative: Iterable[str] = (),
                 unit: Iterable[str] = (), at_least: Mapping[str, float] | None = None,
                 choices: Mapping[str, Iterable[Any]] | None = None) -> None:
    """Raise ``ValueError`` for the first field of ``config`` outside its allowed range.

    Parameters
    ----------
    config
        A config dataclass instance (its class name prefixes the message).
    positive
        Fields that must be finite numbers > 0.
    non_negative
        Fields that must be finite numbers >= 0.
    unit
        Fields that must lie in [0, 1].
    at_least
        Field → lower bound (inclusive), for counts such as ``window >= 1``.
    choices
        Field → the allowed values.
    """
    name = type(config).__name__

    def fail(field: str, what: str) -> None:
        raise ValueError(f"{name}.{field} must be {what}, got {getattr(config, field)!r}")

    for f in positive:
        if not _finite(getattr(config, f)) or not getattr(config, f) > 0:
            fail(f, "a finite number > 0")
    for f in non_negative:
        if not _finite(getattr(config, f)) or not getattr(config, f) >= 0:
            fail(f, "a finite number >= 0")
    for f in unit:
        if not _finite(getattr(config, f)) or not 0 <= getattr(config, f) <= 1:
            fail(f, "in [0, 1]")
    for f, low in (at_least or {}).items():
        if not _finite(getattr(config, f)) or not getattr(config, f) >= low:
            fail(f, f">= {low:g}")
    for f, allowed in (choices or {}).items():
        allowed = tuple(allowed)
        if getattr(config, f) not in allowed:
            fail(f, "one of " + ", ".join(repr(a) for a in allowed))


def _finite(value: Any) -> bool:
    """A finite real number (numpy's included), not a bool."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)
