# The paper's Figs. 5 and 6 as a study: Table I, one design, the stiffness of one actuator and
# of the joint (one and two actuators) against the compressed gas volume, 0 to ¾ v0.
# docs/physics.md#table-i-parameters: 3802 → 60835 N/m; 17.3 → 276.8 N m/rad (two), 8.65 → 138.4 (one).
name: lugo2019_fig5_fig6
model: {parameters: lugo2019}
designs:
  sweep: {hpa_volume: [1.5e-4]}
curves: true
