# What an external moment meets (the felt stiffness), per controller, on the Table I joint at
# K_d = 60 N m/rad and a constant angle:
#   ramp   — a slow 0 → 0.4 N m moment ramp: the quasi-static K_apparent (comparison.csv)
#   probe  — a 16-component multisine moment, 0.1–30 Hz, 5 mN m each: the dynamic stiffness
#            K_app(jω) (dynamic_stiffness.csv/.png) against K_d and the passive joint's
#            K_d + jωB − ω²J_eff; the last 10 s (one 0.1 Hz period) are analysed
# Controllers: the passive joint (valves closed), the paper's controller as printed (its
# virtual spring 2 K_E r² = 11.4 N m/rad), the exact variant and the NMPC with the default
# objective `equilibrium`, and the NMPC as a position servo (objective: position).
name: felt_stiffness
description: Felt stiffness of every controller, quasi-static and over frequency.
model: {parameters: lugo2019}
scenario:
  duration: 6.0
  theta_ref: 1.7
  stiffness_ref: 60.0
  tau_ext: {type: ramp, start_time: 0.5, end_time: 5.5, start: 0.0, end: 0.4}
  initial: {preload_force: 6.0}
controllers:
  - {name: passive, type: passive}
  - {name: paper, type: paper}
  - {name: exact, type: exact, preload_force: 6.0}
  - {name: nmpc, type: nmpc}
  - {name: nmpc_servo, type: nmpc, objective: position}
cases:
  - name: ramp
    set: {}
  - name: probe
    set:
      scenario.duration: 15.0
      scenario.tau_ext: 0.0
      scenario.stiffness_probe: {amplitude: 0.005, frequency_min: 0.1, frequency_max: 30.0,
                                 count: 16, settle: 5.0}
