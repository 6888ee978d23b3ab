# Closed loops on designs and scenarios nobody tuned them for: three HPA designs across the
# reachable range × four scenario types × the default NMPC and the paper's controller.
# Designs (static reachable range, docs: Reference governor):
#   table1 — Table I (v0 0.15 L, C 300 J, S 3.776e-4 m², r 47.7 mm): 17.3–276.8 N m/rad
#   top    — v0 0.2 L, C 400 J, r 45 mm: 11.5–184.8 N m/rad
#   bottom — v0 0.3 L, C 450 J, S 2.5e-4 m², r 40 mm: 2.0–32.0 N m/rad
# Scenario types, each placed in its design's range:
#   paper  — the paper's Section IV shape (θ ± π/4 at 0.1 Hz, 0.5 N m square moment), K_d
#            swinging over the middle of the range
#   stress — K_d near and above the top of the range, θ ± 0.5 rad at 0.25 Hz, 0.5 N m steps
#   low    — K_d near and below the bottom of the range, θ ± 0.6 rad at 0.4 Hz, 0.3 N m
#            steps, a 0.5 N tension floor
#   steps  — steps of θ_ref (±0.35 rad in 20 ms, at 0.5, 3 and 5.5 s) and of K_d (up, then
#            down, across the range, at 1 and 4 s) under a moment ramping from −0.4 to
#            +0.4 N m over 8 s (the joint starts loaded: co-contracted so both cables pull)
# The NMPC is the library default: nothing here is tuned per design or scenario (its load,
# `moment_bound`, is the scenario's largest moment). The paper's controller co-contracts by
# 5 N (preload_force, as in fidelity_study.yaml). tests/test_robustness_matrix.py runs every
# cell for 1.5 s in CI; benchmarks/robustness_matrix.py runs it at full length.
name: robustness_matrix
description: Three designs × four scenario types × NMPC and the paper's controller.
model: {parameters: lugo2019}
plant: {integrator: cvodes, tolerance: 1.0e-9}
scenario:
  duration: 20.0
  theta_ref: {type: sine, offset: 1.5707963267948966, amplitude: 0.7853981633974483, frequency: 0.1}
  stiffness_ref: {type: sine, offset: 50.0, amplitude: 25.0, frequency: 0.1}
  tau_ext: {type: square, baseline: 0.0, amplitude: 0.5, frequency: 0.1, phase: 0.5}
controllers:
  - {name: nmpc, type: nmpc, sample_time: 0.005}
  - {name: paper, type: paper, sample_time: 0.001, preload_force: 5.0}
cases:
  - {name: table1_paper, set: {}}
  - name: table1_stress
    set: &stress
      scenario.duration: 8.0
      scenario.theta_ref: {type: sine, offset: 1.5707963267948966, amplitude: 0.5, frequency: 0.25}
      scenario.stiffness_ref: {type: sine, offset: 255.0, amplitude: 25.0, frequency: 0.25}
      scenario.tau_ext: {type: square, baseline: 0.0, amplitude: 0.5, frequency: 0.25, phase: 0.5}
  - name: table1_low
    set: &low
      scenario.duration: 8.0
      limits.tension_min: 0.5
      scenario.theta_ref: {type: sine, offset: 1.5707963267948966, amplitude: 0.6, frequency: 0.4}
      scenario.stiffness_ref: {type: sine, offset: 25.0, amplitude: 12.0, frequency: 0.4}
      scenario.tau_ext: {type: square, baseline: 0.0, amplitude: 0.3, frequency: 0.4, phase: 0.5}
  - name: table1_steps
    set: &steps
      scenario.duration: 8.0
      scenario.theta_ref: {type: table, times: [0, 0.5, 0.52, 3.0, 3.02, 5.5, 5.52, 8.0],
                           values: [1.5707963267948966, 1.5707963267948966, 1.9207963267948966,
                                    1.9207963267948966, 1.2207963267948966, 1.2207963267948966,
                                    1.5707963267948966, 1.5707963267948966]}
      scenario.stiffness_ref: {type: table, times: [0, 1.0, 1.02, 4.0, 4.02, 8.0],
                               values: [60.0, 60.0, 180.0, 180.0, 30.0, 30.0]}
      scenario.tau_ext: {type: ramp, start_time: 0.0, end_time: 8.0, start: -0.4, end: 0.4}
  - name: top_paper
    set: &top
      model.overrides: {hpa_volume: 2.0e-4, gas_constant: 400.0, pulley_radius: 0.045}
  - name: top_stress
    set:
      <<: [*top, *stress]
      scenario.stiffness_ref: {type: sine, offset: 150.0, amplitude: 40.0, frequency: 0.25}
  - name: top_low
    set:
      <<: [*top, *low]
      scenario.stiffness_ref: {type: sine, offset: 16.0, amplitude: 8.0, frequency: 0.4}
  - name: top_steps
    set:
      <<: [*top, *steps]
      scenario.stiffness_ref: {type: table, times: [0, 1.0, 1.02, 4.0, 4.02, 8.0],
                               values: [40.0, 40.0, 130.0, 130.0, 20.0, 20.0]}
  - name: bottom_paper
    set: &bottom
      model.overrides: {hpa_volume: 3.0e-4, gas_constant: 450.0, piston_area: 2.5e-4, pulley_radius: 0.04}
      scenario.stiffness_ref: {type: sine, offset: 15.0, amplitude: 7.5, frequency: 0.1}
  - name: bottom_stress
    set:
      <<: [*bottom, *stress]
      scenario.stiffness_ref: {type: sine, offset: 28.0, amplitude: 5.0, frequency: 0.25}
  - name: bottom_low
    set:
      <<: [*bottom, *low]
      scenario.stiffness_ref: {type: sine, offset: 8.0, amplitude: 6.0, frequency: 0.4}
  - name: bottom_steps
    set:
      <<: [*bottom, *steps]
      scenario.stiffness_ref: {type: table, times: [0, 1.0, 1.02, 4.0, 4.02, 8.0],
                               values: [10.0, 10.0, 25.0, 25.0, 5.0, 5.0]}
