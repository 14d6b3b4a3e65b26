"""The env's outputs are bit-identical to the stored trace digest (see ``env_trace.py``)."""

from __future__ import annotations

import numpy as np
import pytest
from env_trace import DIGEST_PATH, record


@pytest.mark.filterwarnings("ignore:hand. scenario:UserWarning")
def test_env_outputs_match_the_stored_trace_bit_for_bit():
    stored = dict(np.load(DIGEST_PATH))
    now = record()
    assert sorted(now) == sorted(stored), "the env's output streams changed (keys differ)"
    for key in ("reward", "terminated", "truncated"):
        for world in ("hand", "erbil"):
            np.testing.assert_array_equal(now[f"{world}/{key}"], stored[f"{world}/{key}"], err_msg=f"{world}/{key}")
    changed = [k for k in stored if not np.array_equal(now[k], stored[k])]
    assert not changed, f"streams no longer bit-identical: {changed}"
    assert stored["hand/terminated"].any() and stored["hand/truncated"].any()  # the trace reaches both ends
