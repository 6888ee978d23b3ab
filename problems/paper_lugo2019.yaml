# The paper's Section IV scenario (Figs. 7–13): θ_d = π/2 + (π/4) sin(2π·0.1 t),
# K_joint,d = 50 + 25 sin(2π·0.1 t) N m/rad, τ_ext a 0.5 N m square wave on a 0 baseline at
# 0.1 Hz (phase 0.5: off for the first 5 s, on from 5 s to 10 s, ...), Table I, 20 s.
# Both variants of the paper's controller (docs/physics.md#the-papers-controller, src/bmvsa_ocp/control/paper.py).
name: paper_lugo2019
description: Lugo et al. 2019, Section IV, with the paper's controller as printed and exact.
model:
  parameters: lugo2019
# The paper's rigid-cable model through the moment steps: its controller (no co-contraction)
# would let a cable push for ~0.1 s after each step; the reproduction goes on, flagged (the
# logs, the comparison and the report say when), where a simulation would stop by default.
plant:
  integrator: cvodes
  tolerance: 1.0e-9
  cable_slack: flag
scenario:
  duration: 20.0
  theta_ref: {type: sine, offset: 1.5707963267948966, amplitude: 0.7853981633974483, frequency: 0.1}
  stiffness_ref: {type: sine, offset: 50.0, amplitude: 25.0, frequency: 0.1}
  tau_ext: {type: square, baseline: 0.0, amplitude: 0.5, frequency: 0.1, phase: 0.5}
# A reproduction: every controller keeps the paper's position loop (objective: position, the
# virtual spring K_E = 2500 N/m of Table I); the compliant variant is in nmpc_vs_paper.yaml.
controllers:
  - {name: paper, type: paper, sample_time: 0.001, objective: position}
  - {name: exact, type: exact, sample_time: 0.001, objective: position}
  # the exact variant with the co-contraction a 0.5 N m step needs (≥ 4.24 N, docs)
  - {name: exact_preload, type: exact, sample_time: 0.001, preload_force: 5.0, objective: position}
