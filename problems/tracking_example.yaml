# Tracking: follow sinusoidal angle and stiffness references (the shape of the paper's
# Section IV scenario, five times faster: 0.5 Hz) for 2 s, under a 0.2 N m moment step at 1 s.
name: tracking_example
description: Track theta_ref(t) and K_joint_ref(t) under an external moment step.
transcription:
  points: radau
  degree: 3
  step: 0.0025
problem:
  kind: tracking
  duration: 2.0
  theta_ref: {type: sine, offset: 1.5707963267948966, amplitude: 0.3, frequency: 0.5}
  stiffness_ref: {type: sine, offset: 50.0, amplitude: 10.0, frequency: 0.5}
  tau_ext: {type: step, time: 1.0, before: 0.0, after: 0.2}
  weights: {theta: 100.0, stiffness: 10.0, flow: 1.0e-3}
