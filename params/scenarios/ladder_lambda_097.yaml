# Figure 12: ladder with RLS at a fixed forgetting factor lambda = 0.97, disturbance at t = 15 s.
scenario:
  name: ladder_lambda_097
  description: "Ladder, RLS with fixed forgetting 0.97, 0.8 N·m load for 1 s at t = 15 s (paper Figure 12)"
  figure: '12'
  duration: 20.0
  seed: 1
  law: gpc
  trajectory:
    mode: ladder
    ladder_step_times: [5.0, 10.0, 15.0]
    ladder_step_height: 0.174533
  disturbance:
    load_times: [15.0]
    load_torques: [0.8]
    load_durations: [1.0]
    load_ramps: [0.02]
  estimator:
    forgetting: fixed
    forgetting_factor: 0.97
