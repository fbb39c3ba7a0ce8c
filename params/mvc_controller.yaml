# mvc_controller: self-tuning joint controller (mvc | gpc | pid), one valve_command per
# joint_states sample. Angles in rad, voltages in V, times in s.
# mvc_controller --ros-args --params-file params/mvc_controller.yaml --params-file model.yaml
# (model.yaml: the model file `pam_identify --out` writes, model.* = a, b, delay, integrator,
# offset, sample_time, input_offset, output_unit, covariance. It gives the structure with which
# arx_params are read and, with adaptive: false, the fixed model; see msg_conventions.md
# "mvc_controller"). Every value below except joint_name can be changed at run time
# (`ros2 param set`); a refused value leaves everything as it was.
/**/mvc_controller:
  ros__parameters:
    joint_name: pam_joint     # JointState.name entry to control (read only)
    law: gpc                  # mvc (the paper's eqs. 21-32) | gpc (default) | pid (baseline)
    adaptive: true            # true: newest arx_params; false: the fixed model.* of the file
    start_held: false         # true: hold the valve at 5 V until ~/hold false (read only)
    model_timeout: 0.5        # arx_params older than this [s of joint_states time]: stale, warned
    diagnostics_decimation: 1 # controller_diagnostics with every n-th valve_command (1: each)
    mvc:
      zero_margin: 0.02       # a zero of B with |z| >= 1 - zero_margin is not cancelled (GPC)
      min_b0_ratio: 0.05      # |b0| < ratio * ||B||: vanishing b0, not divided by (GPC instead)
      mvc_strict: false       # true: the literal law even if it cancels an unstable zero
      u_min: 0.0              # lowest output [V]
      u_max: 10.0             # highest output [V]
    gpc:                      # also the tuning of mvc's fallback
      prediction_start: 1     # N1, first predicted sample in the cost [samples], 1..100
      horizon: 25             # N2, last predicted sample [samples], 1..500, >= N1
      control_horizon: 2      # Nu, future moves optimised [samples], 1..50, <= N2 - N1 + 1
      move_weight: 300.0      # lambda, weight of du^2 against the error in degrees [deg^2/V^2]
      observer: [-0.8]        # t1.. of T = 1 + t1 q^-1 + ... (roots inside the unit circle)
      reference_alpha: 0.955  # pole of the reference model restarted at the output, 0..0.999
      step_shaping: 0.85      # pole of the step prefilter (1-b)^n/(1-b q^-1)^n, 0..0.999 (0: off)
      step_shaping_order: 2   # n, order of the step prefilter, 1..4 (2: starts at zero velocity)
      step_threshold: 0.02    # reference increments above this per sample are steps [rad]
      u_min: 0.0              # lowest output [V]
      u_max: 10.0             # highest output [V]
      hold_voltage: 5.0       # output while no model is available [V] (the closed centre)
    pid:                      # tuned on the simulated joint: bench/tune_pid.py (PidConfig)
      kp: 1.05                # proportional gain [V/rad] (DESIGN prototype: 0.015 V/deg), >= 0
      ki: 0.28                # integral gain [V/(rad s)] (prototype: 0.005 V/(deg s)), >= 0
      kd: 0.075               # derivative gain [V s/rad] (prototype: 0.0005 V s/deg), >= 0
      derivative_filter: 0.014  # time constant of the derivative filter [s] (0: none)
      tracking_time_constant: 0.0  # back-calculation anti-windup Tt [s]; 0: sqrt(kd/ki)
      velocity_feedforward: 0.19   # gain on the previewed reference velocity [V s/rad] (0: off)
      feedforward_step_threshold: 0.02  # bigger reference increments per sample: a step [rad]
      derivative_on_measurement: true   # derivative of -y (no kick at steps); false: of the error
      output_offset: 5.0      # output at zero error [V] (the closed centre)
      sample_time: 0.01       # Ts the PID integrates with [s]: keep it the loop's period
      u_min: 0.0              # lowest output [V]
      u_max: 10.0             # highest output [V]
