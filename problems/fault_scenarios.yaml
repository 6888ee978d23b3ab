# Every fault type of scenario.faults, one per case, on a design the fault diagnosis was not
# set on: the top-of-range HPA of problems/robustness_matrix.yaml (v0 0.2 L, C 400 J, r 45 mm).
# A paper-type task (θ ± 0.5 rad at 0.3 Hz, K_d 60 ± 30 N m/rad, a 0.4 N m square moment at
# 0.5 Hz), 2.5 s, the fault at 1 s (the `two` case: a gauge out at 0.8 s, then a valve stuck at
# 1.5 s). The NMPC and the exact law (5 N of co-contraction, its fault screen) diagnose because
# faults are injected (nmpc.fault_diagnosis and fault_diagnosis default on then); `none` asks
# for it explicitly, to show no false alarm without a fault. metadata.json
# of each run lists every injected fault with its detection time and the action, and the
# detections that match no fault as false_alarms (docs/physics.md#fault-detection-and-accommodation).
name: fault_scenarios
description: Each fault type in closed loop on the top-of-range design, with its detection.
model:
  parameters: lugo2019
  overrides: {hpa_volume: 2.0e-4, gas_constant: 400.0, pulley_radius: 0.045}
plant: {integrator: cvodes, tolerance: 1.0e-9}
scenario:
  duration: 2.5
  theta_ref: {type: sine, offset: 1.5707963267948966, amplitude: 0.5, frequency: 0.3}
  stiffness_ref: {type: sine, offset: 60.0, amplitude: 30.0, frequency: 0.3}
  tau_ext: {type: square, baseline: 0.0, amplitude: 0.4, frequency: 0.5, phase: 0.5}
controllers:
  - {name: nmpc, type: nmpc, sample_time: 0.005}
  - {name: exact, type: exact, sample_time: 0.001, preload_force: 5.0}
cases:
  - name: none
    set:
      controllers:
        - {name: nmpc, type: nmpc, sample_time: 0.005, nmpc: {fault_diagnosis: true}}
        - {name: exact, type: exact, sample_time: 0.001, preload_force: 5.0, fault_diagnosis: true}
  - {name: valve_stuck_closed, set: {scenario.faults: [{type: valve_stuck, valve: q21, time: 1.0, flow: 0.0}]}}
  - {name: valve_stuck_open, set: {scenario.faults: [{type: valve_stuck, valve: q11, time: 1.0, flow: -1.5e-5}]}}
  - {name: gauge_dropout, set: {scenario.faults: [{type: gauge_dropout, gauge: P12, time: 1.0, duration: 0.5}]}}
  - {name: gauge_bias, set: {scenario.faults: [{type: gauge_bias, gauge: P22, time: 1.0, bias: -1.5e5}]}}
  - {name: gas_leak, set: {scenario.faults: [{type: gas_leak, accumulator: "11", time: 1.0, rate: 0.2}]}}
  - {name: encoder_glitch, set: {scenario.faults: [{type: encoder_glitch, time: 1.0, offset: -0.03}]}}
  - name: two
    set:
      scenario.faults:
        - {type: gauge_dropout, gauge: P21, time: 0.8, duration: 0.3}
        - {type: valve_stuck, valve: q12, time: 1.5, flow: 0.0}
