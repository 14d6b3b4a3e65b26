"""check_fields: one message naming config, field, rule and value; numpy numbers count, bools do not."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from unav_core.validation import check_fields


@dataclass
class Knobs:
    rate: float = 0.5
    count: int = 3
    share: float = 0.2
    mode: str = "a"


def check(k: Knobs) -> None:
    check_fields(k, positive=("rate",), at_least={"count": 1}, unit=("share",), choices={"mode": ("a", "b")})


def test_valid_values_pass_numpy_numbers_included():
    check(Knobs())
    check(Knobs(rate=np.float32(0.1), count=np.int64(2), share=np.float64(1.0)))


@pytest.mark.parametrize(("field", "value", "rule"), [
    ("rate", 0.0, "a finite number > 0"), ("rate", float("inf"), "a finite number > 0"),
    ("rate", True, "a finite number > 0"), ("rate", "1", "a finite number > 0"), ("count", 0, ">= 1"),
    ("share", 1.5, "in \\[0, 1\\]"), ("mode", "c", "one of 'a', 'b'"),
])
def test_the_message_names_config_field_rule_and_value(field, value, rule):
    with pytest.raises(ValueError, match=f"^Knobs.{field} must be {rule}, got {value!r}$".replace("(", "\\(")):
        check(Knobs(**{field: value}))
