# Hold 10 deg (step at t = 1 s), then a 1.2 N·m load step (21 % of the muscles' torque) at
# t = 5 s that stays: issue 4's target is back within 0.5 deg in <= 0.6 s.
scenario:
  name: hold_load_step
  description: "Hold 10 deg, permanent 1.2 N·m load step at t = 5 s"
  figure: ''
  duration: 10.0
  seed: 1
  law: gpc
  trajectory:
    mode: step
    step_time: 1.0
    step_height: 0.174533
  disturbance:
    load_times: [5.0]
    load_torques: [1.2]
