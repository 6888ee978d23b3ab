# Minimum time under the valve-flow limit: a stiffness change at rest (30 → 200 N m/rad, at
# θ = π/2) and a move with a stiffness change. For the change at rest the answer has a closed
# form: T* = Δva / q_max per line (tests/test_ocp.py checks it).
name: minimum_time_example
description: Fastest stiffness change and fastest move under the 2 L/min valve limit.
transcription:
  intervals: 300
problem:
  kind: minimum_time
  theta_start: 1.5707963267948966
  theta_end: 1.5707963267948966
  stiffness_start: 30.0
  stiffness_end: 200.0
  duration_guess: 2.0
  duration_max: 20.0
batch:
  cases:
    - name: stiffen_at_rest
      set: {}
    - name: move_and_soften
      set: {problem.theta_end: 1.9634954084936207, problem.stiffness_start: 200.0,
            problem.stiffness_end: 50.0}
