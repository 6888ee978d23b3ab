# A task in phases, on one horizon with the state continuous between them:
#   stiffen — 2 s at rest at π/2 − 0.4 rad, from 30 N m/rad to 120 N m/rad (the oil's
#             equilibrium stiffness at the end), the link held at rest there;
#   swing   — free duration in [0.1, 1] s: the valves pump the link;
#   release — free duration in [0.02, 0.3] s with the valves closed (flow_max 0): the link
#             coasts on the gas springs and passes π/2 as fast as it can (a hammer's release).
# The objective is the release speed (θ̇ at the end of the last phase) plus the flow effort.
name: phases_example
description: Stiffen at rest, swing, release with the valves closed.
model:
  parameters: lugo2019
  overrides: {link_inertia: 0.02}
problem:
  kind: phases
  initial: {theta: 1.1707963267948966, stiffness: 30.0}
  phases:
    - name: stiffen
      duration: 2.0
      intervals: 40
      end: {at_rest: true, theta: 1.1707963267948966, stiffness: 120.0}
    - name: swing
      duration_min: 0.1
      duration_max: 1.0
      duration_guess: 0.5
      intervals: 250
    - name: release
      duration_min: 0.02
      duration_max: 0.3
      duration_guess: 0.1
      intervals: 40
      limits: {flow_max: 0.0}
      end: {theta: 1.5707963267948966}
      release: positive
