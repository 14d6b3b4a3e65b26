"""The local-map encoder's pooling by hand: mean and max over a slot's valid roads, padding never wins.

:class:`~unav_core.agents.nets.LocalMapEncoder` with one hidden unit whose weights read only a
road's ``length`` feature (both layers' weights 1, biases 0), so a road of length x embeds as
t(x) = tanh(tanh(x)) and each slot pools to [mean of t over its valid roads, max of t over them].
"""

from __future__ import annotations

import math

import torch

from unav_core.agents.nets import LocalMapEncoder, NetConfig
from unav_core.env.config import LOCAL_MAP_FEATURES

LENGTH, VALID = LOCAL_MAP_FEATURES.index("length"), LOCAL_MAP_FEATURES.index("valid")
SLOTS = (  # (length, valid) of the three roads beyond each of three slots
    ((0.5, 1.0), (1.0, 1.0), (5.0, 0.0)),  # two valid roads; the padded one is longer than both
    ((-1.0, 1.0), (-2.0, 1.0), (0.0, 0.0)),  # negative embeddings: the padding's 0 must not be the max
    ((3.0, 0.0), (3.0, 0.0), (3.0, 0.0)),  # no road beyond the slot
)


def t(x: float) -> float:
    """A road's embedding: the two tanh layers with weight 1 and bias 0 on its length."""
    return math.tanh(math.tanh(x))


EXPECTED = [
    [(t(0.5) + t(1.0)) / 2, t(1.0)],
    [(t(-1.0) + t(-2.0)) / 2, t(-1.0)],
    [0.0, 0.0],
]
"""[mean, max] per slot, computed by hand from :data:`SLOTS`."""


def _local_map() -> torch.Tensor:
    """:data:`SLOTS` as a ``(1, K=3, S=3, F)`` local map (every other feature 0.7, which the weights ignore)."""
    x = torch.full((1, len(SLOTS), 3, len(LOCAL_MAP_FEATURES)), 0.7)
    for k, roads in enumerate(SLOTS):
        for s, (length, valid) in enumerate(roads):
            x[0, k, s, LENGTH], x[0, k, s, VALID] = length, valid
    return x


def _set_weights(encoder: LocalMapEncoder, signs: tuple[float, ...] | None) -> None:
    """First layer reads ``length`` only (weight ``sign``, per member when ``signs``), second layer 1; biases 0."""
    first, second = encoder.road[0], encoder.road[2]
    with torch.no_grad():
        for layer in (first, second):
            layer.weight.zero_()
            layer.bias.zero_()
        if signs is None:  # nn.Linear: weight (n_out, n_in)
            first.weight[0, LENGTH] = 1.0
            second.weight[0, 0] = 1.0
        else:  # EnsembleLinear: weight (members, n_in, n_out)
            for m, sign in enumerate(signs):
                first.weight[m, LENGTH, 0] = sign
                second.weight[m, 0, 0] = 1.0


def test_mean_and_max_pool_over_valid_roads_by_hand():
    encoder = LocalMapEncoder(NetConfig(local_map_hidden=1))
    _set_weights(encoder, None)
    out = encoder(_local_map())
    assert out.shape == (1, len(SLOTS), 2)
    torch.testing.assert_close(out[0], torch.tensor(EXPECTED), rtol=0.0, atol=1e-6)
    # the max differs from the mean wherever a slot has two different roads: the max-pool is seen
    assert abs(EXPECTED[0][1] - EXPECTED[0][0]) > 0.05 and abs(EXPECTED[1][1] - EXPECTED[1][0]) > 0.05


def test_each_member_pools_its_own_embeddings():
    # member 1 reads -length: its embeddings are member 0's negated, so its max is minus member 0's min
    encoder = LocalMapEncoder(NetConfig(local_map_hidden=1), members=2)
    _set_weights(encoder, (1.0, -1.0))
    out = encoder(_local_map().unsqueeze(0).expand(2, -1, -1, -1, -1))
    assert out.shape == (2, 1, len(SLOTS), 2)
    torch.testing.assert_close(out[0, 0], torch.tensor(EXPECTED), rtol=0.0, atol=1e-6)
    flipped = [[-(t(0.5) + t(1.0)) / 2, -t(0.5)], [-(t(-1.0) + t(-2.0)) / 2, -t(-2.0)], [0.0, 0.0]]
    torch.testing.assert_close(out[1, 0], torch.tensor(flipped), rtol=0.0, atol=1e-6)
