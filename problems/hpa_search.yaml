# The smallest accumulators against closed-loop stiffness tracking: NSGA-II over the HPA gas
# volume and the precharge (continuous ranges), every design scored by 2 s of the closed-loop
# task of problems/closed_loop_task.yaml with the default NMPC. Objectives: the total HPA
# volume and the NMPC's stiffness RMS error, both minimised. Within these ranges they do not
# conflict (results/hpa_search): the smallest, lowest-precharge corner wins both, so the front
# is one design there. Resumable: a re-run proposes the same designs and reuses them.
name: hpa_search
description: NSGA-II over v0 and P0, total HPA volume against closed-loop stiffness error.
model: {parameters: lugo2019}
designs:
  search:
    ranges:
      hpa_volume: {min: 5.0e-5, max: 4.0e-4}          # m³
      precharge_pressure: {min: 1.0e6, max: 4.0e6}    # Pa
    objectives: {total_hpa_volume: min, cl_nmpc_stiffness_rms_error: min}
    population: 6
    generations: 3
    seed: 0
static: {deflections: [0.3]}
closed_loop: {file: closed_loop_task.yaml, controllers: [nmpc], duration: 2.0}
