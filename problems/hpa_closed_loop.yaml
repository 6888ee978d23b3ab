# Which precharge and piston area make the joint perform best in closed loop? Six designs
# (P0 × S around Table I), each scored by its static figures and by a 4 s closed loop of the
# default NMPC and the paper's controller (problems/closed_loop_task.yaml): tracking, felt
# stiffness, time outside the limits, oil moved and step time per controller.
name: hpa_closed_loop
description: HPA designs scored in closed loop (NMPC and the paper's controller).
model: {parameters: lugo2019}
designs:
  sweep:
    precharge_pressure: [1.5e6, 2.0e6, 3.0e6]     # Pa (2 MPa: Table I)
    piston_area: [3.0e-4, 3.776e-4]               # m² (3.776e-4: Table I)
static: {deflections: [0.3]}
requirement: {stiffness_min: 25.0, stiffness_max: 75.0, deflection: 0.3}
heatmap: {x: precharge_pressure, y: piston_area, metric: cl_nmpc_theta_rms_error}
closed_loop: {file: closed_loop_task.yaml, controllers: [nmpc, paper]}
