# Rest-to-rest moves of the joint, π/2 → π/2 + π/8 rad, each holding one joint stiffness.
# The levels span the reachable range with Table I (17.30 to 276.8 N m/rad, docs/physics.md#table-i-parameters),
# plus one level below and one above it: those cases cannot hold their stiffness and report
# by how much they miss. Each level is moved in 1 s (relaxed) and in 0.3 s (the valve flow
# then works at up to ~90 % of its limit and the gas-volume limits bind at the range's ends).
name: stiffness_sweep
description: >-
  Joint stiffness sweep: rest-to-rest move pi/2 -> pi/2 + pi/8 holding K_joint within 1 %.
model:
  parameters: lugo2019
  gas_law: isothermal
limits:
  flow_max: 3.3333333e-5        # 2 L/min per valve
  tension_min: 0.0
transcription:
  points: radau
  degree: 3
  step: 0.004                   # N = duration / 4 ms: resolves the 39 Hz mode at 277 N m/rad
problem:
  kind: point_to_point
  duration: 1.0
  theta_start: 1.5707963267948966   # π/2
  theta_end: 1.9634954084936207     # π/2 + π/8
  stiffness: 50.0
  stiffness_tolerance: 0.01
  weights: {stiffness: 10.0, flow: 1.0e-3}
batch:
  sweep:
    problem.stiffness: [15.0, 17.31, 25.0, 40.0, 60.0, 80.0, 100.0, 130.0, 160.0, 200.0,
                        240.0, 265.0, 276.8, 300.0]
    problem.duration: [1.0, 0.3]
