# Which accumulators (gas volume, precharge), piston area and pulley radius let the joint hold
# 20 to 200 N m/rad over ±0.3 rad of passive deflection, and what does each choice cost?
# HPA volumes are catalogue sizes (0.075, 0.16, 0.32, 0.5 L); precharge P0 sets C = P0 v0.
name: hpa_sizing
description: Static HPA sizing sweep (stiffness ranges, deflection capacity, pressures).
model: {parameters: lugo2019}
designs:
  sweep:
    hpa_volume: [7.5e-5, 1.5e-4, 1.6e-4, 3.2e-4, 5.0e-4]   # m³ (1.5e-4: Table I)
    precharge_pressure: [1.0e6, 2.0e6, 4.0e6]               # Pa (2 MPa: Table I)
    piston_area: [2.5e-4, 3.776e-4, 5.0e-4]                 # m² (3.776e-4: Table I)
static: {deflections: [0.1, 0.3, 0.6]}
requirement: {stiffness_min: 20.0, stiffness_max: 200.0, deflection: 0.3}
heatmap: {x: hpa_volume, y: precharge_pressure, metric: "joint_stiffness_max@0.3rad"}
# task figures: the rest-to-rest move of point_to_point_example.yaml (π/2 → 3π/4 in 0.8 s at
# 100 N m/rad under 0.3 N m) solved for every design; per-design tables in designs/<id>/
task: {file: point_to_point_example.yaml}
