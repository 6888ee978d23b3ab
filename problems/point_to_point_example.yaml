# Point to point: one rest-to-rest move π/2 → π/2 + π/4 in 0.8 s at 100 N m/rad, carrying a
# constant 0.3 N m moment (the cables then need co-contraction, chosen automatically).
name: point_to_point_example
description: Rest-to-rest move holding 100 N m/rad under a constant external moment.
transcription:
  step: 0.004
problem:
  kind: point_to_point
  duration: 0.8
  theta_start: 1.5707963267948966
  theta_end: 2.356194490192345
  stiffness: 100.0
  stiffness_tolerance: 0.01
  tau_ext: 0.3
  weights: {stiffness: 10.0, flow: 1.0e-3}
