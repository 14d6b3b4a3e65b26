"""The deviation register: every place where this artifact differs from the paper, in one list.

Each :class:`Deviation` quotes the paper (section, equation or algorithm step), says what the
artifact does instead and why, and names the run overrides (``{"section.field": value}``, as
:mod:`unav_core.study.registry.overrides` reads them) that restore the paper's reading — or why no
override can (CARLA is not available on this machine). The entries marked ``one_switch`` are the
paper's explicit reading built as switches: the as-written Proposed Method turns all of them on
(:func:`as_written_settings`, read by :mod:`unav_core.study.registry.methods`), and the one-switch study
(:mod:`unav_core.study.experiments.fidelity`) flips each alone from the engineered model to measure what it
changes. The register is rendered to ``paper_tables/deviations.md`` by
:mod:`unav_core.report.deviation_report`, with the measured effect of each switch.

:data:`PAPER_VALUES` lists the values the paper states (or names without a value), each with its
place in the paper; :func:`unav_core.study.experiments.fidelity.uncovered_paper_values` checks them against
the config defaults and returns those that differ (or that the paper leaves open) and have no
register entry — a test requires that list to be empty.

This module holds data only and imports nothing from the study, so the method registry can read it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

ENGINEERED = "proposed_engineered"
"""Key of the engineered model (today's defaults) in :data:`unav_core.study.registry.methods.METHODS`."""


@dataclass(frozen=True)
class Deviation:
    """One deviation of the artifact from the paper.

    Parameters
    ----------
    key
        Identifier (``snake_case``), the row id in ``deviations.md`` and the one-switch table.
    topic
        A few words naming it.
    paper
        Where the paper says it (section / equation / algorithm step) and its words, quoted briefly.
    artifact
        What the artifact does instead.
    why
        Why it does so.
    restore
        Overrides that restore the paper's reading on top of ``method``'s configs; empty when
        none can (then ``not_restorable`` says why).
    not_restorable
        Why no override restores the paper's reading (e.g. "not possible here: no CARLA").
    method
        Method whose configs ``restore`` applies to (its sections must exist there).
    config_keys
        Config fields whose defaults this entry explains (checked against :data:`PAPER_VALUES`).
    one_switch
        A switch of the paper's explicit reading: on in the as-written Proposed Method and flipped
        alone in the one-switch study.
    """

    key: str
    topic: str
    paper: str
    artifact: str
    why: str
    restore: Mapping[str, Any] = field(default_factory=dict)
    not_restorable: str = ""
    method: str = ENGINEERED
    config_keys: tuple[str, ...] = ()
    one_switch: bool = False

    def __post_init__(self) -> None:
        if not self.key.isidentifier() or self.key != self.key.lower():
            raise ValueError(f"Deviation key {self.key!r} must be a snake_case identifier")
        if bool(self.restore) == bool(self.not_restorable):
            raise ValueError(f"Deviation {self.key!r}: give either the overrides that restore the paper's reading "
                             "or why none can (not_restorable), not both and not neither")
        if self.one_switch and not self.restore:
            raise ValueError(f"Deviation {self.key!r}: a one-switch deviation needs its restoring overrides")
        object.__setattr__(self, "restore", dict(self.restore))


@dataclass(frozen=True)
class PaperValue:
    """A value the paper states, or a quantity it names without a value (``value=None``).

    Parameters
    ----------
    key
        Where the artifact keeps it: ``"section.field"`` of a run's configs (read from ``method``'s
        default configs), ``"difficulty.<field>"`` (:class:`~unav_core.tasks.difficulty.DifficultyConfig`),
        ``"profile.<field>"`` (the quick profile), ``"method.builder"`` or ``"optimizer"``.
    value
        The paper's value (in the artifact's units); ``None`` when the paper names it but gives none.
    where
        The paper's location and words.
    method
        Method whose default configs hold the artifact's value.
    """

    key: str
    value: Any
    where: str
    method: str = ENGINEERED


_CFG = "Training configuration"
_A1 = "Algorithm 1"

PAPER_VALUES: tuple[PaperValue, ...] = (
    PaperValue("method.builder", "ppo", f"{_CFG}: 'RL Algorithm: PPO'"),
    PaperValue("ppo.use_lstm", True, f"{_CFG}: 'Memory Module: LSTM'"),
    PaperValue("ppo.learning_rate", 3e-4, f"{_CFG}: 'Learning Rate: 0.0003'"),
    PaperValue("sac.learning_rate", 3e-4, f"{_CFG}: 'Learning Rate: 0.0003' (read as shared by the baselines)",
               method="sac"),
    PaperValue("ppo.gamma", 0.99, f"{_CFG}: 'Discount Factor: 0.99'"),
    PaperValue("sac.gamma", 0.99, f"{_CFG}: 'Discount Factor: 0.99'", method="sac"),
    PaperValue("reward.gamma", 0.99, f"{_CFG}: 'Discount Factor: 0.99' (the shaping potential's γ)"),
    PaperValue("ppo.batch_size", 64, f"{_CFG}: 'Batch Size: 64'"),
    PaperValue("sac.batch_size", 64, f"{_CFG}: 'Batch Size: 64'", method="sac"),
    PaperValue("train.total_episodes", 10_000, f"{_CFG}: 'Training Episodes: 10,000'"),
    PaperValue("profile.train_episodes", 10_000, "Training performance: 'trained fo 10.000 episodes'"),
    PaperValue("optimizer", "Adam", f"{_CFG}: 'Optimizer: Adam'"),
    PaperValue("curriculum.start_level", 0, f"{_A1} step 6: 'Set curriculum level k = 1' (1-based; the "
               "artifact counts levels from 0)"),
    PaperValue("curriculum.window", None, "Eq. 27: 'SR_k = 1/N Σ ...' — N named, no value"),
    PaperValue("curriculum.threshold", None, "Eq. 28: 'if SR_K ≥ τ' — τ named, no value"),
    PaperValue("curriculum.signal", "evaluation", "Eq. 27 text: 'computed over the most recent N evaluation "
               "episodes'"),
    PaperValue("curriculum.sample_tau", None, "Eq. 10: 'exp(−τ|D(g) − μ_k|)' — τ named, no value"),
    PaperValue("difficulty.n_levels", None, "Eq. 8: 'G = G_1 ∪ ... ∪ G_k' — K named, no value"),
    PaperValue("difficulty.weights", None, "Eq. 7: 'D(g) = α d(g) + β c(g) + η o(g) + δ m(g)' — no values"),
    PaperValue("reward.goal_bonus", None, "Reward: '+R_goal if d(s_t, g) ≤ ε' — no value"),
    PaperValue("reward.step_cost", None, "Reward: 'r_step pre step' — no value"),
    PaperValue("reward.collision_penalty", None, "Reward: '−r_collision if collision' — no value"),
    PaperValue("reward.shaping_tau", None, "Eq. 5: 'R_shaping = −τ d_geo(s_t, g)' — τ named, no value"),
    PaperValue("reward.shaping_mode", "paper", "Eq. 5: 'R_shaping(s_t, g) = −τ d_geo(s_t, g)'"),
    PaperValue("ppo.clip_coef", None, "Eq. 23: 'clip(r_t(θ), 1 − ε, 1 + ε)' — ε named, no value"),
    PaperValue("ppo.gae_lambda", None, "Eq. 22: '(γ τ_GAE)^l' — no value"),
    PaperValue("ppo.vf_coef", None, "Eq. 26: 'C_1 L_value' — no value"),
    PaperValue("ppo.ent_coef", None, "Eq. 26: 'C_2 L_entropy' — no value"),
    PaperValue("ppo.schedule", "episode", f"{_A1} steps 7–20: one PPO update after every episode"),
    PaperValue("ppo.bptt_steps", 0, f"{_A1} step 16: 'Store transition (s_t, g, a_t, R_t, s_t+1, h_t, done)' — "
               "no truncation named (0 = whole episodes)"),
    PaperValue("env.observe_position", True, "Eq. 2: 'S_t = [X_t, Y_t, V_t, O_t, G_t]', 'X_t, Y_t: current "
               "coordinates'"),
    PaperValue("env.local_map", "ego_graph", f"{_A1} step 5: 'Initialize CNN/graph encoder'; {_CFG}: 'receive "
               "local map feature'"),
)
"""Values the paper states or names, with their place in the paper, in the artifact's config keys."""


_SWITCHED_ON = "the as-written Proposed Method turns it on; the engineered model keeps it off"

DEVIATIONS: tuple[Deviation, ...] = (
    # ------------------------------------------------------------ the paper's explicit reading, as switches
    Deviation(
        "state_position", "State: current coordinates",
        "Eq. 2: 'S_t = [X_t, Y_t, V_t, O_t, G_t]', 'X_t, Y_t: current coordinates'; after the training "
        "configuration: the model 'receive[s] ... current position, goal encoding'.",
        "The engineered state has no absolute position: the out-roads of the current node, the ego features "
        "(speed V_t, heading, time fraction, last wait) and the goal relative to the vehicle.",
        "A relative goal vector is translation-invariant and transfers across cities; absolute coordinates "
        f"are city-specific. With env.observe_position the ego features gain X_t, Y_t normalised to [0, 1] "
        f"within the study area's bounding box (V_t is the speed feature); {_SWITCHED_ON}.",
        {"env.observe_position": True}, config_keys=("env.observe_position",), one_switch=True),
    Deviation(
        "local_map", "State: local-map encoder",
        "Algorithm 1 step 5: 'Initialize CNN/graph encoder'; Methodology: 'trained using a convolutional neural "
        "network/graph encoder'; the model 'receive[s] local map feature ... and obstacles indicator'.",
        "The engineered state sees one hop: the current node's out-roads only (angle to goal, length, class, "
        "congestion, obstacle/closure seen, next degree, U-turn, end-to-goal distance).",
        "A graph encoder over the ego graph, not a raster CNN: the world is a road graph (a raster of a "
        "graph re-learns its connectivity from pixels and costs a rasterisation per env step), and the "
        "encoder's output stays aligned with the action slots. env.local_map='ego_graph' adds, per out-road "
        "slot, the roads 2..env.local_map_hops hops beyond it (closures and obstacles sensed within "
        "sensor_range_m, congestion, dead ends, length, angle and distance to the goal), pooled per slot by "
        f"agents.nets.LocalMapEncoder; {_SWITCHED_ON}.",
        {"env.local_map": "ego_graph"}, config_keys=("env.local_map",), one_switch=True),
    Deviation(
        "update_schedule", "PPO update schedule",
        "Algorithm 1 steps 7–20: 'for episode = 1 to MaxEpisodes ... Compute advantages A_t using GAE. Update "
        "actor and critic using PPO clipped loss' — one update per episode.",
        "One PPO update per 64 envs × 32 steps = 2,048-transition rollout (about 250 updates in 10,000 "
        "episodes), 4 epochs of 4 minibatches.",
        "Vectorised rollouts are CleanRL's standard form and what makes 10,000 episodes fit the 2-core "
        "budget. ppo.schedule='episode' is Algorithm 1 exactly: one env per run, one update per finished "
        "episode on its transitions, minibatches of ppo.episode_minibatch = 64 transitions, policy lag 0 "
        "(recorded per episode in the log); a run's seeds train as an episode-synchronous population (each "
        "member drives its own episode, then one update batched over the members learns each member's own, "
        "agents/ppo/episode.py); "
        f"{_SWITCHED_ON}.",
        {"ppo.schedule": "episode"}, config_keys=("ppo.schedule",), one_switch=True),
    Deviation(
        "batch_size_reading", "Reading of 'Batch Size: 64'",
        "Training configuration: 'Batch Size: 64'.",
        "Read as 64 sequences of bptt_steps = 8 steps per minibatch (512 transitions).",
        "Recurrent PPO samples whole sequences (CleanRL ppo_atari_lstm); the plainer reading is 64 "
        "transitions, restored by ppo.batch_size = 8 (8 sequences × 8 steps) under the rollout schedule, and "
        "by ppo.schedule='episode' (minibatches of 64 transitions) in the as-written model.",
        {"ppo.batch_size": 8}, config_keys=("ppo.batch_size",)),
    Deviation(
        "memory_length", "LSTM memory length",
        "Algorithm 1 step 16: 'Store transition (s_t, g, a_t, R_t, s_t+1, h_t, done)' — no truncation; the "
        "LSTM 'summarize[s] the past observations' (bottlenecks, dead ends, earlier detours).",
        "Truncated BPTT of ppo.bptt_steps = 8 steps against episodes of 20–120 steps.",
        "Short sequences batch well (CleanRL's replay from the stored state). ppo.bptt_steps = 0 back-"
        f"propagates through whole episodes; {_SWITCHED_ON}.",
        {"ppo.bptt_steps": 0}, config_keys=("ppo.bptt_steps",), one_switch=True),
    Deviation(
        "curriculum_signal", "Curriculum advance signal",
        "Eq. 27 text: 'Success rate is computed over the most recent N evaluation episodes'; Algorithm 1 "
        "step 21: 'Evaluate recent success rate SR_k'.",
        "SR_k over the most recent N training episodes played at the current level.",
        "Training episodes cost nothing extra. curriculum.signal='evaluation' computes SR_k over the most "
        "recent N greedy evaluation episodes (not trained on), curriculum.eval_episodes = 25 every "
        "curriculum.eval_every_episodes = 100 training episodes, on the current level's training tasks (no "
        f"held-out task decides the curriculum); {_SWITCHED_ON}.",
        {"curriculum.signal": "evaluation"}, config_keys=("curriculum.signal",), one_switch=True),
    Deviation(
        "shaping_form", "Distance shaping: potential vs literal Eq. 5",
        "Eq. 5: 'R_shaping(s_t, g) = −τ d_geo(s_t, g)'.",
        "Potential-based shaping w·τ·(d(s) − γ·d(s')), d(s') = 0 at terminal states (Ng et al. 1999).",
        "The potential form leaves the optimal policy unchanged; the literal term pays for ending episodes "
        f"early (a collision stops a stream of negative rewards). reward.shaping_mode='paper' is Eq. 5 as "
        f"written; {_SWITCHED_ON}.",
        {"reward.shaping_mode": "paper"}, config_keys=("reward.shaping_mode",), one_switch=True),
    # ---------------------------------------------------------------- choices the paper leaves open
    Deviation(
        "reward_constants", "Goal, step and collision constants",
        "Reward: '+R_goal if d(s_t, g) ≤ ε; r_step pre step; −r_collision if collision'; Eq. 5 τ; Eq. 6 "
        "R_smooth — no values given.",
        "R_goal = 10, r_step = 0.05, r_collision = 10, τ = 1/km, ε = 0 (arrival at the goal node), R_smooth "
        "= turn 0.02·(1 − cos Δheading)/2, U-turn 0.1, stop-go 0.02; a sparse-to-dense ramp of the shaping "
        "weight over the first 30 % of training.",
        "The paper gives no values; these make crossing a typical 2 km task worth about as much shaping as a "
        "fifth of the goal bonus (env/config.py).",
        not_restorable="the paper gives no values to restore",
        config_keys=("reward.goal_bonus", "reward.step_cost", "reward.collision_penalty", "reward.shaping_tau")),
    Deviation(
        "wait_action", "The wait action and its cost",
        "The paper names no action space and no wait action.",
        "Discrete(K + 1): K out-road slots plus a wait of one traffic interval, charged reward.wait_cost = 0.02 "
        "on top of the step cost.",
        "Waiting lets a closure or a jam clear; without its cost PPO-family runs collapsed into parking "
        "(measured). reward.wait_cost = 0 removes the extra cost; the action itself has no switch.",
        {"reward.wait_cost": 0.0}, config_keys=("reward.wait_cost",)),
    Deviation(
        "step_limit_terminal", "Step limit treated as terminal",
        "Algorithm 1 steps 10–17: 'for t = 0 to T ... if done then break' — T and the done flag not defined.",
        "Step limit max(32, ceil(3 × route hops)); reaching it is a terminal transition for the learner (no "
        "bootstrap), with time_frac in the state (Pardo et al. 2018).",
        "Bootstrapping at the limit told the critic that waiting out the clock leads on to more value.",
        not_restorable="the paper defines neither T nor what ends an episode; there is no other reading to restore"),
    Deviation(
        "greedy_evaluation", "Greedy evaluation",
        "Results: success rates reported without the evaluation's action mode.",
        "Learners are evaluated greedily (most likely valid action); train_eval runs also evaluate the sampled "
        "policy (Table 6's stochastic sensitivity column).",
        "Greedy is the common deterministic evaluation (SB3); both are reported.",
        not_restorable="not a config switch: every train_eval run reports both action modes"),
    Deviation(
        "reward_scale", "PPO reward scale 0.1",
        "Training configuration: no reward scaling named.",
        "ppo.reward_scale = 0.1 multiplies rewards before GAE, the value target and the LSTM input r_t−1.",
        "Unscaled, the value loss dominated the shared network's gradient and LSTM-PPO collapsed to waiting "
        "(measured on an 800 m Erbil crop).",
        {"ppo.reward_scale": 1.0}, config_keys=("ppo.reward_scale",)),
    Deviation(
        "ppo_standard", "PPO and PPO-LSTM baselines: standard hyperparameters",
        "Table 3: 'PPO: Standard reinforcement learning'; Eq. 21–26 name ε, τ_GAE, C_1, C_2 without values.",
        "CleanRL's / the PPO paper's values: clip ε = 0.2, GAE λ = 0.95, C_1 = 0.5, C_2 = 0.01, 4 epochs, "
        "gradient-norm clip 0.5, per-minibatch advantage normalisation; Adam (eps 1e-5).",
        "The paper gives no values; the baselines keep the standard implementation (CleanRL-like).",
        not_restorable="the paper gives no values to restore",
        config_keys=("ppo.clip_coef", "ppo.gae_lambda", "ppo.vf_coef", "ppo.ent_coef")),
    Deviation(
        "sac_standard", "SAC baseline: target entropy and replay ratio",
        "Table 3: 'SAC: Soft actor critic reinforcement learning' — no settings.",
        "Discrete SAC (Christodoulou 2019) with target entropy 0.5 · log(#valid actions) per state and 4 "
        "gradient steps of 64 transitions per vector step of 64 envs (each transition drawn about 4 times).",
        "A per-state target over the valid actions only (masked roads); 0.98 · log|A| (Christodoulou) kept "
        "the policy nearly uniform over the roads. sac.target_entropy_scale = 0.98 restores his value.",
        {"sac.target_entropy_scale": 0.98}, method="sac", config_keys=("sac.target_entropy_scale",)),
    Deviation(
        "curriculum_constants", "Curriculum constants",
        "Eq. 7–10, 27–28 name α, β, η, δ, K, τ (sampling and threshold) and N without values.",
        "Equal weights (0.25 each), K = 5 levels (quantiles of D), sampling τ = 10, N = 100, threshold 0.7.",
        "The paper gives no values.",
        not_restorable="the paper gives no values to restore",
        config_keys=("curriculum.window", "curriculum.threshold", "curriculum.sample_tau", "difficulty.n_levels",
                     "difficulty.weights")),
    Deviation(
        "road_slots", "K = 8 road slots",
        "The paper defines no action space.",
        "Actions are the out-road slots of the current node, K = env.max_actions_roads = 8 in every city (the "
        "largest out-degree of the six city cores), plus wait.",
        "One K for all cities lets one policy transfer between them (leave-one-city-out).",
        not_restorable="the paper defines no action space to restore"),
    Deviation(
        "sensor_model", "Sensor-miss model",
        "Simulation environment: CARLA 'RGB cameras, LiDAR sensors, and GPS observations' — no sensor model "
        "on the graph.",
        "Obstacles and closures are sensed on the current node's out-roads (and within 150 m for the planner "
        "view and the local map), each (road, interval) missed with env.sensor_miss_rate = 0.05.",
        "Partial observability is the paper's argument for the LSTM; the rate is a typical miss rate, not "
        "the paper's. env.sensor_miss_rate = 0 gives perfect sensing.",
        {"env.sensor_miss_rate": 0.0}, config_keys=("env.sensor_miss_rate",)),
    Deviation(
        "study_areas", "5-km study areas",
        "Table 2: 'Baghdad 15,200 nodes, 21,400 edges' ... (whole-city graphs).",
        "Each city is the OSM drivable network within 5 km of its centre; tasks are at most 3 km long.",
        "SUMO recording and the training of every city, method and seed must fit 2 cores in two hours.",
        not_restorable="not possible here: the 2-core machine's SUMO and training time (Profile.radius_m "
                       "scales the areas, not a run override)"),
    Deviation(
        "mesoscopic_sumo", "Mesoscopic SUMO",
        "Simulation environment: 'the traffic simulator was integrated to simulate traffic congestion and "
        "dynamic urban traffic flow'.",
        "SUMO in its mesoscopic mode records per-edge speeds that the graph env replays; the closed-loop "
        "study drives the trained policies in SUMO itself.",
        "Measured (traffic/config.py): the microscopic model accumulates queues at these networks' "
        "unsignalised junctions even at low demand (no one-way flags, signals or turn lanes in the data) and "
        "costs 4–20 min per recorded hour of Baghdad against 13–30 s mesoscopic.",
        not_restorable="not possible here: TrafficConfig.mesoscopic = False is a world setting, not a run "
                       "override, and the microscopic model does not stay stationary on these networks"),
    Deviation(
        "no_carla", "No CARLA",
        "Simulation environment: 'The CARLA simulator was used to generate realistic autonomous driving ... "
        "RGB cameras, LiDAR sensors'.",
        "No CARLA: the vehicle moves on the OSM graph with SUMO traffic; obstacles, closures and collisions "
        "come from an events model.",
        "CARLA needs a GPU and its own maps; the paper's Iraqi maps are not CARLA towns.",
        not_restorable="not possible here: no CARLA (no GPU, no CARLA maps of the cities)"),
    Deviation(
        "equation_typos", "Equations read as their standard forms",
        "Eq. 16: 'C_t = C_t ⊙ C_{t−1} + i_t ⊙ c̃_t'; Eq. 21: 'R_t + γ V(s_t, g) − V(s_t, g)'; Eq. 22: "
        "'Σ_{l=1}^{T−t} (γ τ_GAE)^l δ_{t+l}'.",
        "The standard LSTM (f_t ⊙ C_{t−1}), TD residual (γ V(s_{t+1})) and GAE (sum from l = 0).",
        "As printed the equations are not the methods they name (LSTM, GAE).",
        not_restorable="typos: the printed forms are not the named methods"),
    Deviation(
        "quick_breadth", "Breadth of the quick profile",
        "Training configuration: 'Training Episodes: 10,000' for every model; Table 8's ablations; "
        "leave-one-city-out generalization; no number of seeds.",
        "The quick profile (`make reproduce`'s default) trains every learned run the paper's 10,000 episodes, "
        "on the 3 cities with data x 3 seeds: Tables 5-7 for every method, the one-switch study on Baghdad, "
        "leave-one-city-out and the spatial hold-out with Baghdad held out, closed-loop SUMO, and the budget "
        "curve from the main runs' own snapshots (1,000 / 3,000 / 10,000). It does not train Table 8's four "
        "ablations, the hold-outs of Mosul and Erbil, or the mechanism ladders but the budget curve; the paper "
        "profile trains all of them on every city x 5 seeds (its budget curve to 100,000 episodes). Every table "
        "states its n.",
        "Two hours on 2 cores at 10,000 episodes per run: `unav estimate` (2-core AMD EPYC, probes of 300 "
        "episodes) puts Tables 5-7 at about 76 min of training and evaluation on 2 workers and the one-switch "
        "study at about 15 and the hold-outs at about 21 per held-out city; Table 8's ablations on Baghdad "
        "would add about 65 min, more than the two hours leave, so they are the floor dropped (the hold-outs, "
        "a lower floor, fit beside the rest). The as-written model, trained as Algorithm 1 (one env per run, "
        "policy lag 0), costs 0.86-1.29 ms per env step (the engineered model 0.09-0.15): floors are dropped, "
        "never episodes.",
        not_restorable="the breadth is the profile's (`Profile.table8_cities`, `generalization_cities`, `ladders`, "
                       "`one_switch`), not a run's override: `make reproduce PROFILE=paper` trains all of it"),
    Deviation(
        "convergence_criterion", "Convergence: the first common evaluation at 50 % success",
        "Tables 5, 6 and 8: convergence in episodes ('420 episodes') or as 'Fast' / 'Medium' — no criterion "
        "and no task set named.",
        "Convergence is the first greedy evaluation on the city's fixed held-out yardstick (100 tasks, the six "
        "scenarios in turn, every train.eval_every_episodes = 500 training episodes) at or above 50 % "
        "success, the same for every method (study.run_health.common_convergence); convergence on each "
        "run's own training tasks is kept beside it for diagnosis only.",
        "A curriculum trains on easier tasks than a uniform sampler: only a common yardstick compares methods.",
        not_restorable="the paper names no criterion to restore"),
    Deviation(
        "tolerance_bands", "Tolerance bands of the paper's values",
        "Results: rates printed to one or two decimals; the number of evaluation episodes is not stated.",
        "A value reproduces when its 95 % interval lies inside the paper's band: the Wilson 95 % interval of "
        "the paper's rate at an assumed n = 100 evaluation episodes, widened by the printed rounding "
        "(paper_tables/expected/claims.yaml); contradicted when it lies entirely outside.",
        "The paper states no n and its digits bound it only from below (the headline success rate in "
        "paper_tables/expected/claims.yaml, printed to one decimal, needs n >= 35); our own noise "
        "enters through our interval, not the band.",
        not_restorable="the paper states no n to restore"),
)
"""Every deviation, the paper's explicit reading (``one_switch``) first."""


def get_deviation(key: str) -> Deviation:
    """The register entry ``key``.

    Raises
    ------
    ValueError
        If ``key`` is not in the register (the message lists the keys).
    """
    for d in DEVIATIONS:
        if d.key == key:
            return d
    raise ValueError(f"unknown deviation {key!r}: expected one of {', '.join(d.key for d in DEVIATIONS)}")


def one_switch_deviations() -> tuple[Deviation, ...]:
    """The switches of the paper's explicit reading, in register order."""
    return tuple(d for d in DEVIATIONS if d.one_switch)


def as_written_settings() -> dict[str, Any]:
    """Every one-switch deviation's restoring overrides together: the as-written model's settings on
    top of the engineered model's."""
    settings: dict[str, Any] = {}
    for d in one_switch_deviations():
        settings.update(d.restore)
    return settings


def covered_keys() -> set[str]:
    """Config keys some register entry explains."""
    return {k for d in DEVIATIONS for k in d.config_keys}
