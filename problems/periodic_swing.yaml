# Periodic swings of the link, θ_ref = π/2 + 0.3 sin(2π t / T), one period T with every state
# periodic (x(T) = x(0)): the orbit a joint settles into when the motion repeats. The cost is
# on tracking (weight 100 on (θ − θ_ref)²) and on the flow through the valves; the question is
# how much oil a variable stiffness saves per cycle against the best constant stiffness (the
# oil's equilibrium stiffness held at one level chosen by the solver), at three periods.
name: periodic_swing
description: One period of a periodic swing, variable against constant stiffness.
model:
  parameters: lugo2019
transcription:
  intervals: 200
problem:
  kind: periodic
  period: 1.0
  theta_ref: {type: sine, offset: 1.5707963267948966, amplitude: 0.3, frequency: 1.0}
  stiffness_mode: variable
  weights: {theta: 100.0, flow: 1.0e-3}
batch:
  cases:
    - {name: T2_variable, set: {problem.period: 2.0, problem.theta_ref.frequency: 0.5}}
    - name: T2_constant
      set: {problem.period: 2.0, problem.theta_ref.frequency: 0.5, problem.stiffness_mode: constant}
    - {name: T1_variable, set: {}}
    - {name: T1_constant, set: {problem.stiffness_mode: constant}}
    - {name: T0.5_variable, set: {problem.period: 0.5, problem.theta_ref.frequency: 2.0}}
    - name: T0.5_constant
      set: {problem.period: 0.5, problem.theta_ref.frequency: 2.0, problem.stiffness_mode: constant}
