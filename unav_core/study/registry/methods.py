"""What each method of the paper is — the one registry every other part of the artifact reads.

A :class:`Method` says how a method is labelled in each table, which tables it appears in,
and how a run of it is built: its learner (``"ppo"``, ``"sac"``) or planner (``"astar"``,
``"astar_replan"``, ``"oracle"``) and the config *settings* it applies on top of the defaults —
written in the same ``"section.field"`` form as a run's overrides
(:mod:`unav_core.study.registry.overrides`). Adding a method is one entry in :data:`METHODS`.

The Proposed Method is the paper's model *as written*: the engineered model (LSTM + curriculum on
the artifact's defaults) with every switch of the paper's explicit reading on
(:func:`unav_core.study.registry.deviations.as_written_settings`: the Eq. 2 position, the local-map graph
encoder, Algorithm 1's per-episode updates, whole-episode memory, Eq. 27's evaluation signal and
Eq. 5's literal shaping). The ablations of Table 8 are that model with one component removed
("without curriculum" is its own trained method). The engineered model stays as one row,
``proposed_engineered``, in Tables 6–8. The PPO, PPO-LSTM and SAC baselines keep their standard
settings (register entries ``ppo_standard``, ``sac_standard``).

====================  ========  ======  ==========  ==============  =======  ===========
method                learner   memory  goals       difficulty      shaping  as written
====================  ========  ======  ==========  ==============  =======  ===========
proposed              PPO       LSTM    curriculum  Eq. 7, 4 terms  Eq. 5    yes
proposed_engineered   PPO       LSTM    curriculum  Eq. 7, 4 terms  pot.     no
ppo                   PPO       MLP     uniform     —               pot.     no
ppo_lstm              PPO       LSTM    uniform     —               pot.     no
sac                   SAC       MLP     uniform     —               pot.     no
no_lstm               PPO       MLP     curriculum  Eq. 7, 4 terms  Eq. 5    yes
no_curriculum         PPO       LSTM    uniform     —               Eq. 5    yes
distance_only         PPO       LSTM    curriculum  distance only   Eq. 5    yes
no_shaping            PPO       LSTM    curriculum  Eq. 7, 4 terms  no       yes
astar                 plan once on free-flow travel times, blind to events (paper's A*)
astar_replan          replan at every node with what the vehicle senses (added reference)
oracle                time-dependent shortest path with full knowledge (upper bound, added)
====================  ========  ======  ==========  ==============  =======  ===========
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from ...tasks.difficulty import DISTANCE_ONLY
from .deviations import ENGINEERED, as_written_settings

Table = Literal["table6", "table7", "table8", "closed_loop"]
PLANNER_KINDS = ("astar", "astar_replan", "oracle")
LEARNER_KINDS = ("ppo", "sac")


@dataclass(frozen=True)
class Method:
    """One configuration of the comparison.

    Parameters
    ----------
    key
        Identifier used in run specs, cache keys and the ``method`` column of every table.
    label
        Row label in the paper's Tables 6 and 7 (ours for methods the paper does not have).
    builder
        ``"ppo"`` or ``"sac"`` (a learner is trained) or a planner kind of :data:`PLANNER_KINDS`.
    tables
        Tables the method appears in (``"table6"``, ``"table7"``, ``"table8"``, ``"closed_loop"``).
    settings
        Config settings on top of the defaults (``{"ppo.use_lstm": False}``), applied before a
        run's own overrides.
    table7_label, table8_label
        Labels where Table 7 / Table 8 name the method differently.
    alias_of
        Key of the method with the same configuration: trained once, reported under both names.
    in_paper
        ``False`` for the reference rows this artifact adds (replanning A*, oracle).
    seeds
        ``"all"`` (every seed of the profile) or ``"one"`` (deterministic methods: the oracle).
    """

    key: str
    label: str
    builder: str
    tables: frozenset[str]
    settings: Mapping[str, Any] = field(default_factory=dict)
    table7_label: str | None = None
    table8_label: str | None = None
    alias_of: str | None = None
    in_paper: bool = True
    seeds: Literal["all", "one"] = "all"

    def __post_init__(self) -> None:
        if self.builder not in LEARNER_KINDS + PLANNER_KINDS:
            raise ValueError(f"Method {self.key!r}: builder must be one of "
                             f"{', '.join(LEARNER_KINDS + PLANNER_KINDS)}, got {self.builder!r}")

    @property
    def learned(self) -> bool:
        """Whether a learner is trained (its convergence episodes and collapse flags mean something)."""
        return self.builder in LEARNER_KINDS

    @property
    def trained_as(self) -> str:
        """Key of the method whose runs this method's rows come from (itself unless an alias)."""
        return self.alias_of or self.key

    def label_in(self, table: Table) -> str:
        """The method's label as printed in ``table``."""
        if table == "table8" and self.table8_label is not None:
            return self.table8_label
        if table == "table7" and self.table7_label is not None:
            return self.table7_label
        return self.label


_T6, _T7, _T8, _CL = "table6", "table7", "table8", "closed_loop"
_ENGINEERED = {"ppo.use_lstm": True, "sampler.kind": "curriculum"}
_PROPOSED = {**_ENGINEERED, **as_written_settings()}

METHODS: dict[str, Method] = {m.key: m for m in (
    Method("astar", "A*", "astar", frozenset({_T6, _T7, _CL}), table7_label="A*"),
    Method("ppo", "PPO", "ppo", frozenset({_T6, _T7, _CL}), {"ppo.use_lstm": False, "sampler.kind": "uniform"},
           table7_label="DRL"),
    Method("ppo_lstm", "PPO-LSTM", "ppo", frozenset({_T6, _T7}), {"ppo.use_lstm": True, "sampler.kind": "uniform"},
           table7_label="DRL-LSTM"),
    Method("sac", "SAC", "sac", frozenset({_T6, _T7, _CL}), {"sampler.kind": "uniform"}),
    Method("proposed", "Proposed Method", "ppo", frozenset({_T6, _T7, _T8, _CL}), _PROPOSED,
           table7_label="Proposed", table8_label="Full proposed model"),
    Method(ENGINEERED, "Proposed (engineered defaults)", "ppo", frozenset({_T6, _T7, _T8}), _ENGINEERED,
           table7_label="Proposed (engineered)", table8_label="Full model (engineered defaults)", in_paper=False),
    Method("astar_replan", "Replanning A* (added)", "astar_replan", frozenset({_T6, _T7, _CL}), in_paper=False),
    Method("oracle", "Oracle, full knowledge (added)", "oracle", frozenset({_T6, _T7}), in_paper=False,
           seeds="one"),
    Method("no_lstm", "Without LSTM", "ppo", frozenset({_T8}), {**_PROPOSED, "ppo.use_lstm": False}),
    Method("no_curriculum", "Without curriculum", "ppo", frozenset({_T8}), {**_PROPOSED, "sampler.kind": "uniform"}),
    Method("distance_only", "Distance-only difficulty", "ppo", frozenset({_T8}),
           {**_PROPOSED, "sampler.difficulty_weights": DISTANCE_ONLY}),
    Method("no_shaping", "No reward shaping", "ppo", frozenset({_T8}), {**_PROPOSED, "reward.shaping_tau": 0.0}),
)}
"""Every method, by key, in the paper's row order of Table 6, then Table 8's ablations."""


def get_method(key: str) -> Method:
    """Return the registered method ``key``.

    Raises
    ------
    ValueError
        If ``key`` is not a registered method (the message lists them).
    """
    return lookup(METHODS, key, "method")


def lookup(registry: Mapping[str, Any], key: str, what: str) -> Any:
    """``registry[key]``, or a ``ValueError`` naming the unknown ``what`` and the allowed keys."""
    if key not in registry:
        raise ValueError(f"unknown {what} {key!r}: expected one of {', '.join(registry)}")
    return registry[key]


def methods_in(table: Table) -> tuple[str, ...]:
    """Keys of the methods of ``table``, in row order (Table 8: the full model first, then the
    engineered model)."""
    keys = [k for k, m in METHODS.items() if table in m.tables]
    if table == "table8":
        keys.sort(key=lambda k: (k != "proposed", k != ENGINEERED))
    return tuple(keys)


def method_label(key: str, *, table: Table = "table6") -> str:
    """The paper's label of method ``key`` as printed in ``table``."""
    return get_method(key).label_in(table)


def trained_methods() -> tuple[str, ...]:
    """Keys of the learned methods that are trained (aliases left out: they reuse another's runs)."""
    return tuple(k for k, m in METHODS.items() if m.learned and m.alias_of is None)


def planner_methods() -> tuple[str, ...]:
    """Keys of the planners."""
    return tuple(k for k, m in METHODS.items() if not m.learned)


def aliases() -> dict[str, str]:
    """Alias key → the key of the method whose runs it reuses."""
    return {k: m.alias_of for k, m in METHODS.items() if m.alias_of is not None}
