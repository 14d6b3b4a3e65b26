"""Navigation tasks: difficulty D(g) (Eq. 7–9), task sets, scenarios and the curriculum (Eq. 10, 27–28)."""
