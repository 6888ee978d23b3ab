# The "VSA hammer" (Garabini et al., IROS 2011): store energy in the springs and release it
# for the largest link speed. From rest at a static equilibrium at θ_start = π/2 − 0.4 rad, the
# link passes θ_release = π/2 at t = 0.5 s as fast as the limits allow; a hammer head adds
# 0.02 kg m² to the link. `variable` lets the oil change the stiffness freely; `constant`
# holds the oil's equilibrium stiffness at one level (the solver's own, then a sweep of fixed
# levels that cross-checks it); `free_time` lets the release come at any t ≤ 1 s.
name: vsa_hammer
description: Largest link speed at theta_release, variable against constant stiffness.
model:
  parameters: lugo2019
  overrides: {link_inertia: 0.02}
transcription:
  step: 0.0025                  # 200 intervals over 0.5 s
problem:
  kind: max_velocity
  theta_start: 1.1707963267948966   # π/2 − 0.4
  theta_release: 1.5707963267948966 # π/2
  duration: 0.5
  stiffness_mode: variable
batch:
  cases:
    - {name: variable, set: {}}
    - {name: constant, set: {problem.stiffness_mode: constant}}
    - {name: constant_K30, set: {problem.stiffness_mode: constant, problem.stiffness_level: 30.0}}
    - {name: constant_K60, set: {problem.stiffness_mode: constant, problem.stiffness_level: 60.0}}
    - {name: constant_K80, set: {problem.stiffness_mode: constant, problem.stiffness_level: 80.0}}
    - {name: constant_K120, set: {problem.stiffness_mode: constant, problem.stiffness_level: 120.0}}
    - {name: constant_K200, set: {problem.stiffness_mode: constant, problem.stiffness_level: 200.0}}
    - name: free_time
      set: {problem.duration: null, problem.duration_max: 1.0, transcription.intervals: 300}
