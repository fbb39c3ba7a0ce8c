# Figures 13(a) and 15: ladder with RLS at a fixed forgetting factor lambda = 0.99.
scenario:
  name: ladder_lambda_099
  description: "Ladder, RLS with fixed forgetting 0.99 (paper Figures 13a, 15)"
  figure: '13a'
  duration: 20.0
  seed: 1
  law: gpc
  trajectory:
    mode: ladder
    ladder_step_times: [5.0, 10.0, 15.0]
    ladder_step_height: 0.174533
  estimator:
    forgetting: fixed
    forgetting_factor: 0.99
