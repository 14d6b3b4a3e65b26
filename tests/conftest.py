"""Shared fixtures: small real crops of the shared road data."""

from __future__ import annotations

import pytest

from unav_core.graph import RoadGraph, load_city_graph


@pytest.fixture(scope="session")
def erbil_crop() -> RoadGraph:
    """The real Erbil network within 1.5 km of the centre (compiled once, then cached)."""
    graph, _ = load_city_graph("erbil", radius_m=1500.0)
    return graph
