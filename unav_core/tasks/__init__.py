"""Navigation tasks, in import order: difficulty D(g) (Eq. 7–9), scenario types, task sets and goal
pools, scenario sampling (the task dataset), the curriculum (Eq. 10, 27–28) and the spatial hold-out."""
