# What the physics beyond the paper changes (issue 11): the paper's controller and the default
# NMPC closed around plants that carry one component more than the paper's ideal joint, then
# all of them, on the paper's Section IV scenario and on the stress scenario of
# nmpc_vs_paper.yaml. `*_all` closes the NMPC on the ideal model around the full plant (model
# mismatch), `*_all_model` gives the NMPC the full model too (the paper's controller ignores
# the model's components: its rows there equal `*_all`). changes.csv/.md list what each
# case changes against its baseline (case − baseline, per controller); stiffness_ranges.csv/.md
# the static range of each case's plant (ideal, supply-capped, bladder-bounded, cables in
# series). Component values (docs: Physics components): a 2 L/min proportional valve rated at
# 3.5 MPa on a 6 MPa supply, 35 Hz spool, 2 % overlap; seal friction F_c = 10 N, F_s = 15 N per
# piston (2 r F_c ≈ 0.95 N m at the joint); a 0.5 m hose of 8 mm bore per line; N2 with
# τ_th = 2 s; steel rope 1e6 N/m. The link is given 1e-3 kg m² of inertia in every case (elastic
# cables make it a degree of freedom of its own), so the cases differ by their components only.
# The paper's controller co-contracts by 5 N (preload_force, as exact_preload in
# nmpc_vs_paper.yaml): without it a cable would go slack at the first moment step (5 s) and the
# rigid plant's run would stop there, leaving nothing to compare the components on.
name: fidelity_study
description: The paper's controller and the NMPC on plants with valves, friction, hoses, heat and elastic cables.
model:
  parameters: lugo2019
  overrides: {link_inertia: 1.0e-3}
plant: {integrator: cvodes, tolerance: 1.0e-9}
scenario:
  duration: 20.0
  theta_ref: {type: sine, offset: 1.5707963267948966, amplitude: 0.7853981633974483, frequency: 0.1}
  stiffness_ref: {type: sine, offset: 50.0, amplitude: 25.0, frequency: 0.1}
  tau_ext: {type: square, baseline: 0.0, amplitude: 0.5, frequency: 0.1, phase: 0.5}
controllers:
  - {name: paper, type: paper, sample_time: 0.001, preload_force: 5.0}
  - {name: nmpc, type: nmpc, sample_time: 0.005, nmpc: {horizon: 20}}
cases:
  - {name: paper_ideal, set: {}}
  - name: paper_valve
    baseline: paper_ideal
    set:
      plant.valve: {type: orifice, supply_pressure: 6.0e6, rated_flow: 3.3333e-5,
                    rated_pressure_drop: 3.5e6, bandwidth: 35.0, deadband: 0.02}
  - {name: paper_friction, baseline: paper_ideal, set: {plant.friction: {coulomb: 10.0, stribeck: 15.0}}}
  - {name: paper_line, baseline: paper_ideal, set: {plant.line: {length: 0.5, diameter: 0.008}}}
  - {name: paper_thermal, baseline: paper_ideal, set: {plant.gas_law: thermal, plant.thermal_time_constant: 2.0}}
  - {name: paper_cable, baseline: paper_ideal, set: {plant.cable: {stiffness: 1.0e6}}}
  - {name: paper_bladder, baseline: paper_ideal, set: {limits.gas_pressure_min_ratio: 1.1}}
  - name: paper_all
    baseline: paper_ideal
    set: &all_plant
      plant.valve: {type: orifice, supply_pressure: 6.0e6, rated_flow: 3.3333e-5,
                    rated_pressure_drop: 3.5e6, bandwidth: 35.0, deadband: 0.02}
      plant.friction: {coulomb: 10.0, stribeck: 15.0}
      plant.line: {length: 0.5, diameter: 0.008}
      plant.gas_law: thermal
      plant.thermal_time_constant: 2.0
      plant.cable: {stiffness: 1.0e6}
  - name: paper_all_model
    baseline: paper_all
    set: &all_model
      model.valve: {type: orifice, supply_pressure: 6.0e6, rated_flow: 3.3333e-5,
                    rated_pressure_drop: 3.5e6, bandwidth: 35.0, deadband: 0.02}
      model.friction: {coulomb: 10.0, stribeck: 15.0}
      model.line: {length: 0.5, diameter: 0.008}
      model.gas_law: thermal
      model.thermal_time_constant: 2.0
      model.cable: {stiffness: 1.0e6}
  - name: stress_ideal
    set: &stress
      scenario.duration: 8.0
      scenario.theta_ref: {type: sine, offset: 1.5707963267948966, amplitude: 0.5, frequency: 0.25}
      scenario.stiffness_ref: {type: sine, offset: 255.0, amplitude: 25.0, frequency: 0.25}
      scenario.tau_ext: {type: square, baseline: 0.0, amplitude: 0.5, frequency: 0.25, phase: 0.5}
  - name: stress_valve
    baseline: stress_ideal
    set:
      <<: *stress
      plant.valve: {type: orifice, supply_pressure: 6.0e6, rated_flow: 3.3333e-5,
                    rated_pressure_drop: 3.5e6, bandwidth: 35.0, deadband: 0.02}
  - name: stress_all
    baseline: stress_ideal
    set: {<<: [*stress, *all_plant]}
  - name: stress_all_model
    baseline: stress_all
    set: {<<: [*stress, *all_model]}
