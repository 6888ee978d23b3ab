# NMPC against the paper's controller, side by side, on three scenarios (the NMPC is the
# library default, control/nmpc.py NmpcSettings: SQP real-time iteration, Radau degree 2):
#   paper   — the paper's Section IV scenario (Figs. 7–13), 20 s
#   stress  — near full stiffness (K_d up to 280 N m/rad, above the reachable 276.8) with a
#             large, fast motion and 0.5 N m steps at 0.25 Hz: the limits bind
#   robust  — the paper scenario with plant–model mismatch in the plant only (gas with heat
#             transfer, τ_th = 1 s, fast motion adiabatic; C +10 %, piston mass −20 %) and
#             proprioceptive sensing only: a 16-bit
#             encoder (the joint rate by differencing it at each controller's sample time) and
#             5 kPa gauge noise
# The NMPC sees only the encoder and the gauges and estimates the external moment
# (nmpc.disturbance: estimate, the default); `preview` would give it the signal in advance.
# Objectives (what θ_d and K_d mean): `paper` is the paper's controller as printed (position
# loop through its fixed virtual spring); `exact_preload` and `nmpc` use the default
# `equilibrium` (the joint rests at θ_d with stiffness K_d and yields to the moment by
# τ_ext/K_d); `nmpc_servo` holds θ on θ_d (objective: position), for comparison.
name: nmpc_vs_paper
description: Direct-collocation NMPC (SQP-RTI) against the paper's controller.
model: {parameters: lugo2019}
plant: {integrator: cvodes, tolerance: 1.0e-9}
scenario:
  duration: 20.0
  theta_ref: {type: sine, offset: 1.5707963267948966, amplitude: 0.7853981633974483, frequency: 0.1}
  stiffness_ref: {type: sine, offset: 50.0, amplitude: 25.0, frequency: 0.1}
  tau_ext: {type: square, baseline: 0.0, amplitude: 0.5, frequency: 0.1, phase: 0.5}
controllers:
  - {name: paper, type: paper, sample_time: 0.001}
  - {name: exact_preload, type: exact, sample_time: 0.001, preload_force: 5.0}
  - name: nmpc            # the library default: SQP-RTI (qrqp), Radau degree 2, JIT
    type: nmpc
    sample_time: 0.005
    nmpc: {horizon: 20, disturbance: estimate}
  - {name: nmpc_servo, type: nmpc, objective: position, sample_time: 0.005, nmpc: {horizon: 20}}
cases:
  - name: paper
    set: {}
  - name: stress
    set:
      scenario.duration: 8.0
      scenario.theta_ref: {type: sine, offset: 1.5707963267948966, amplitude: 0.5, frequency: 0.25}
      scenario.stiffness_ref: {type: sine, offset: 255.0, amplitude: 25.0, frequency: 0.25}
      scenario.tau_ext: {type: square, baseline: 0.0, amplitude: 0.5, frequency: 0.25, phase: 0.5}
      controllers:   # adds the converged NMPC (IPOPT, same transcription; not real time) and
                     # the real-time NMPC without its reference governor (governor: false)
        - {name: paper, type: paper, sample_time: 0.001}
        - {name: exact_preload, type: exact, sample_time: 0.001, preload_force: 5.0}
        - {name: nmpc, type: nmpc, sample_time: 0.005, nmpc: {horizon: 20}}
        - {name: nmpc_servo, type: nmpc, objective: position, sample_time: 0.005,
           nmpc: {horizon: 20}}
        - {name: nmpc_ungoverned, type: nmpc, sample_time: 0.005,
           nmpc: {horizon: 20, governor: false}}
        - {name: nmpc_ipopt, type: nmpc, sample_time: 0.005,
           nmpc: {horizon: 20, solver: ipopt, jit: false}}
  - name: robust
    set:
      scenario.duration: 10.0
      plant.gas_law: thermal
      plant.thermal_time_constant: 1.0
      plant.scale: {gas_constant: 1.1, piston_mass: 0.8}
      sensors: {encoder_resolution: 9.587e-5, pressure_noise: 5000.0, velocity: difference, seed: 7}
