# The closed-loop task problems/hpa_closed_loop.yaml scores every design by: the paper's
# Section IV shape (θ ± π/4, here at 0.25 Hz; K_d 50 ± 25 N m/rad; a 0.5 N m square moment),
# 4 s, the default NMPC and the paper's controller (5 N of co-contraction). Every design's
# parameters replace the model's here, and the plant shares them.
name: closed_loop_task
description: The closed-loop task of the HPA design study.
model: {parameters: lugo2019}
plant: {integrator: cvodes, tolerance: 1.0e-9}
scenario:
  duration: 4.0
  theta_ref: {type: sine, offset: 1.5707963267948966, amplitude: 0.7853981633974483, frequency: 0.25}
  stiffness_ref: {type: sine, offset: 50.0, amplitude: 25.0, frequency: 0.25}
  tau_ext: {type: square, baseline: 0.0, amplitude: 0.5, frequency: 0.5, phase: 0.5}
controllers:
  - {name: nmpc, type: nmpc, sample_time: 0.005}
  - {name: paper, type: paper, sample_time: 0.001, preload_force: 5.0}
