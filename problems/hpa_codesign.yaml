# Co-design: the smallest HPAs (gas volume v0, one per chamber, four in all) with which the joint
# makes a rest-to-rest move π/2 → 3π/4 in 0.6 s under a constant 0.3 N m moment while holding a
# low joint stiffness within 1 %. Table I's v0 = 0.15 L reaches down to 17.3 N m/rad only; the
# softest state has every gas volume at v_max = v0, so holding K needs at least
# v0 ≈ 4 r² P0 S² / (K (1 + tol)) with the precharge P0 kept (2 MPa): 0.2570 L at 10 N m/rad.
# The move itself (acceleration, the load's force imbalance) costs a little more; the optimum
# is checked against a sweep over v0 in tests/test_codesign.py.
name: hpa_codesign
description: Smallest HPA gas volume for a loaded move at a low held stiffness (co-design).
model: {parameters: lugo2019}
limits:
  flow_max: 3.3333333e-5        # 2 L/min per valve
transcription:
  step: 0.004
problem:
  kind: point_to_point
  duration: 0.6
  theta_start: 1.5707963267948966   # π/2
  theta_end: 2.356194490192345      # 3π/4
  stiffness: 10.0
  stiffness_tolerance: 0.01
  tau_ext: 0.3
  weights: {stiffness: 10.0, flow: 1.0e-3}
codesign:
  hpa_volume: {min: 5.0e-5, max: 1.0e-3}   # m³ (0.05 to 1 L); the solve starts at max
  precharge: fixed_pressure                # C = P0 v0, P0 = 2 MPa of Table I
  volume_weight: 100.0                     # on 4 v0 in litres: the flow-effort regularisation
                                           # then moves v0* by ~2e-6 of it
batch:
  sweep:
    problem.stiffness: [8.0, 10.0, 15.0]
  cases:
    - name: stiffness=10__fixed_gas_constant   # C = 300 Pa m³ kept: P0 = C / v0 falls with v0
      set: {problem.stiffness: 10.0, codesign.precharge: fixed_gas_constant}
    - name: stiffness=10__free_precharge       # P0 a decision too, within 1 to 4 MPa
      set: {problem.stiffness: 10.0, codesign.precharge: {min: 1.0e6, max: 4.0e6}}
