# What `unav check` compares: the paper's tables (the CSV files beside this one), the tolerance
# band of every numeric comparison, and the paper's qualitative claims as machine-checkable rules.
# The paper's numbers live only in this folder; see README.md for where each one comes from.
#
# Verdicts (unav_core/report/check/verdicts.py holds the thresholds): a value is "reproduced"
# when its 95% interval lies inside the band, "contradicted" when it lies entirely outside,
# "inconclusive" otherwise; a claim is "reproduced" when it holds in >= 95% of city-stratified
# bootstrap resamples of the runs, "contradicted" at <= 5%, "inconclusive" in between; "no data"
# (the generated table, row or value is missing, or the row is marked "no data"), and, for
# values, "not compared" (the paper's value has no stated unit or is a qualitative label; a
# claim below checks it instead).
#
# A band says how far the PAPER's number may lie from what it estimates: its rounding and its
# own sampling error. It is independent of our noise, which enters through our interval.
# `binomial` bands: the Wilson 95% interval of the paper's rate over n episodes, widened on both
# sides by `rounding` (half the last printed digit), in percentage points.

tolerances:
  success_rate_pct:
    binomial: {n: 100, rounding: 0.5}
    unit: percentage points
    why: >-
      The paper states neither its number of evaluation episodes nor of seeds (one run is
      implied). Its printed digits bound n from below only: 91.4% needs n >= 35 (32/35), Table 8's
      3.96% needs n >= 101 (4/101). We take n = 100 episodes, about the smallest n its printed
      values allow; a larger n would narrow the band and the paper gives no ground for one. At
      n = 100 the Wilson 95% interval of 91.4% is [84.3, 95.5]; success rates in Tables 5-8 are
      printed as whole percents, so 0.5 points of rounding are added on each side. (The earlier
      rationale, 1.96*sqrt(0.1*0.9/350) for a +-5 band, is 3.1 points, and 350 was not the
      paper's n.)
  collision_rate_pct:
    binomial: {n: 100, rounding: 0.05}
    unit: percentage points
    why: >-
      Same unstated n as the success rate (n = 100 episodes); rates near 3-12% have a skewed
      interval (Wilson at n = 100: 3.5% -> [1.3, 9.2]). Collision rates are printed with one
      decimal (Table 8 with two), so 0.05 points of rounding are added on each side.
  convergence_episodes:
    rel: 0.25
    unit: relative (fraction of the paper's value)
    why: >-
      The paper defines no convergence criterion; 25% is wide enough for a different but
      reasonable criterion and narrow enough to separate 420 (full model) from 560-820 (ablations).
  nodes:
    rel: 0.25
    unit: relative (fraction of the paper's value)
    why: >-
      The paper does not state the study area or the graph simplification; counts within 25%
      indicate a comparable network, beyond that a different area or simplification.
  edges:
    rel: 0.25
    unit: relative (fraction of the paper's value)
    why: Same as nodes; generated edges are undirected road segments (a two-way road counts once).

# Per table: the key columns that identify a row, and for each paper column the generated
# column it is compared with and the tolerance used (or why it is not compared).
tables:
  table2_dataset:
    keys: [city]
    columns:
      nodes: {generated: nodes, tolerance: nodes}
      edges: {generated: edges, tolerance: edges}
  table5_cities:
    keys: [city]
    columns:
      success_rate_pct: {generated: success_rate_pct, tolerance: success_rate_pct}
      collision_rate_pct: {generated: collision_rate_pct, tolerance: collision_rate_pct}
      path_length_paper_units:
        generated: path_length_m
        why: the paper gives no unit for path length (93-118 cannot be metres on 5 km city cores)
      convergence_label:
        generated: convergence_episodes
        why: qualitative label; checked by claim table5_convergence_labels
  table6_baselines:
    keys: [method]
    columns:
      success_rate_pct: {generated: success_rate_pct, tolerance: success_rate_pct}
      collision_rate_pct: {generated: collision_rate_pct, tolerance: collision_rate_pct}
      convergence_speed_label:
        generated: convergence_episodes
        why: qualitative label; checked by claim table6_convergence_labels
  table7_city_methods:
    keys: [city, method]
    columns:
      success_rate_pct: {generated: success_rate_pct, tolerance: success_rate_pct}
      collision_rate_pct: {generated: collision_rate_pct, tolerance: collision_rate_pct}
      path_length_paper_units:
        generated: path_length_m
        why: the paper gives no unit for path length
  table8_ablation:
    keys: [method]
    columns:
      success_rate_pct: {generated: success_rate_pct, tolerance: success_rate_pct}
      collision_rate_pct: {generated: collision_rate_pct, tolerance: collision_rate_pct}
      convergence_episodes: {generated: convergence_episodes, tolerance: convergence_episodes}

# Rules (on the tables' IQMs, and again on every bootstrap resample of the runs for the support;
# "order" and "compare" are strict inequalities; a resample in which a cell has no value, e.g.
# no run converged, does not satisfy the claim):
#   value:   generated[subject].metric within the tolerance band of `paper`
#   order:   metric strictly decreasing along `order` (per `group` value if given)
#   extreme: the `expect` keys are the len(expect) highest (which: max) or lowest (min) of `among`;
#            rows without data are left out, and the detail says which rows were compared
#   compare: generated[subject].metric `relation` generated[other].metric for every other
#   groups:  max(metric over `lower`) < min(metric over `higher`) (rows with data only)
#   threshold: metric >= at_least in every row with data
claims:
  - id: headline_success
    text: The proposed framework reaches a 91.4% success rate
    source: Abstract; Conclusions
    rule: value
    table: table6_baselines
    key: method
    subject: proposed
    metric: success_rate_pct
    paper: 91.4
    tolerance: success_rate_pct
  - id: headline_collision
    text: The proposed framework reduces the collision rate to 3.5%
    source: Abstract; Conclusions; Table 6
    rule: value
    table: table6_baselines
    key: method
    subject: proposed
    metric: collision_rate_pct
    paper: 3.5
    tolerance: collision_rate_pct
  - id: baselines_success_order
    text: "Success rate: proposed > SAC > PPO > A*"
    source: Table 6; Abstract ("performs better than PPO, PPO-LSTM, SAC and classical A*")
    rule: order
    table: table6_baselines
    key: method
    metric: success_rate_pct
    order: [proposed, sac, ppo, astar]
  - id: baselines_collision_order
    text: "Collision rate: A* > PPO > SAC > proposed"
    source: Table 6
    rule: order
    table: table6_baselines
    key: method
    metric: collision_rate_pct
    order: [astar, ppo, sac, proposed]
  - id: astar_highest_collision
    text: A* has the highest collision rate of the compared methods
    source: Table 6; Section 4 ("failed to adapt ... to dynamic obstacle and traffic changes")
    rule: extreme
    table: table6_baselines
    key: method
    metric: collision_rate_pct
    which: max
    among: [astar, ppo, ppo_lstm, sac, proposed]
    expect: [astar]
  - id: proposed_beats_ppo_lstm
    text: The proposed method has a higher success rate than PPO-LSTM
    source: Abstract ("performs better than PPO, PPO-LSTM, SAC and classical A*")
    rule: compare
    table: table6_baselines
    key: method
    metric: success_rate_pct
    subject: proposed
    relation: ">"
    others: [ppo_lstm]
  - id: table6_convergence_labels
    text: The proposed method ("Fast") converges in fewer episodes than PPO and SAC ("Medium")
    source: Table 6; Training performance ("Unlike PPO ... faster learning")
    rule: compare
    table: table6_baselines
    key: method
    metric: convergence_episodes
    subject: proposed
    relation: "<"
    others: [ppo, sac]
  - id: city_method_order
    text: "In every city: proposed > DRL-LSTM > DRL > A* in success rate"
    source: Table 7
    rule: order
    table: table7_city_methods
    key: method
    group: city
    metric: success_rate_pct
    order: [proposed, ppo_lstm, ppo, astar]
  - id: erbil_best_city
    text: Erbil is the city with the highest success rate
    source: Section 4 ("highest performance was achieved in Erbil"); Tables 5 and 7
    rule: extreme
    table: table5_cities
    key: city
    metric: success_rate_pct
    which: max
    among: [baghdad, mosul, basra, najaf, diyala, erbil]
    expect: [erbil]
  - id: diyala_najaf_hardest
    text: Diyala and Najaf are the most difficult cities (lowest success rates)
    source: Section 4 ("most difficult environment observed in Diyala and Najaf"); Table 5
    rule: extreme
    table: table5_cities
    key: city
    metric: success_rate_pct
    which: min
    among: [baghdad, mosul, basra, najaf, diyala, erbil]
    expect: [diyala, najaf]
  - id: table5_convergence_labels
    text: Cities labelled "Fast" converge in fewer episodes than cities labelled "Medium"
    source: Table 5 (Fast - Baghdad, Basra, Erbil; Medium - Mosul, Diyala, Najaf)
    rule: groups
    table: table5_cities
    key: city
    metric: convergence_episodes
    lower: [baghdad, basra, erbil]
    higher: [mosul, diyala, najaf]
  - id: ablations_lower_success
    text: Every ablation has a lower success rate than the full model
    source: Table 8; Conclusions ("each component ... contributed positively")
    rule: compare
    table: table8_ablation
    key: method
    metric: success_rate_pct
    subject: proposed
    relation: ">"
    others: [no_lstm, no_curriculum, distance_only, no_shaping]
  - id: ablations_higher_collision
    text: Every ablation has a higher collision rate than the full model
    source: Table 8
    rule: compare
    table: table8_ablation
    key: method
    metric: collision_rate_pct
    subject: proposed
    relation: "<"
    others: [no_lstm, no_curriculum, distance_only, no_shaping]
  - id: ablations_slower_convergence
    text: Every ablation needs more episodes to converge than the full model
    source: Table 8
    rule: compare
    table: table8_ablation
    key: method
    metric: convergence_episodes
    subject: proposed
    relation: "<"
    others: [no_lstm, no_curriculum, distance_only, no_shaping]
  - id: curriculum_converges_faster
    text: Curriculum learning converges faster than training without curriculum
    source: Table 8 ("Slower convergence"); Conclusions ("significantly improved training efficiency")
    rule: compare
    table: table8_ablation
    key: method
    metric: convergence_episodes
    subject: proposed
    relation: "<"
    others: [no_curriculum]
  - id: no_shaping_worst
    text: Removing reward shaping is the most harmful ablation (lowest success rate)
    source: Table 8 ("Sparse reward problem")
    rule: extreme
    table: table8_ablation
    key: method
    metric: success_rate_pct
    which: min
    among: [proposed, no_lstm, no_curriculum, distance_only, no_shaping]
    expect: [no_shaping]
  - id: cross_city_generalization
    text: Strong generalization to unseen city maps (leave-one-city-out)
    source: Abstract ("cross city evaluation proven strong generalize ability across invisible cities maps")
    note: >-
      The paper gives no number; this artifact reads "strong" as keeping at least 90% of the
      seen-city success rate on every held-out city (generalization_score = unseen / seen).
    rule: threshold
    table: generalization
    key: city
    metric: generalization_score
    at_least: 0.9
