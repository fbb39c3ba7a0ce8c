# mrls_estimator: online ARX estimation (paper eqs. 13-20) from joint_states and valve_applied.
# mrls_estimator --ros-args --params-file params/mrls_estimator.yaml --params-file model.yaml
# (model.yaml: the model file `pam_identify --out` writes; it sets model.a, model.b, ... and is
# the initial estimate and covariance. Without it the node warns once and starts from a default
# model, see msg_conventions.md "mrls_estimator"). Angles in rad, voltages in V.
# Every value below can be changed at run time (`ros2 param set`) except joint_name and model.*;
# a changed setting restarts the recursion from the current estimate and covariance.
/**/mrls_estimator:
  ros__parameters:
    joint_name: pam_joint          # JointState.name entry to estimate (read only)
    diagnostics_decimation: 1      # mrls_diagnostics with every n-th arx_params (1: each)
    save_model_file: ''            # where ~/save_model writes the estimate ('': it refuses)
    # adaptive: Kulhavy's directional forgetting (eqs. 13-20); fixed: exponential forgetting
    # with forgetting_factor (the paper's 0.97 / 0.99 runs); none: plain RLS (eqs. 11-12).
    forgetting: adaptive
    forgetting_factor: 0.99        # lambda for forgetting=fixed, in [0.5, 1]
    rho: 0.99                      # rho of eq. 17 (adaptive), in [0, 1]
    nu0: 1.0e-06                   # initial nu of eq. 18 (adaptive), in [0, 1e6]
    lambda0: 0.001                 # initial lambda of eq. 20 (adaptive) [rad^2], in (0, 1e6]
    phi0: 1.0                      # initial forgetting coefficient phi of eq. 17, in (0, 1]
    initial_covariance: 1000.0     # C0 = value * I when the model file has no covariance
    # C0 = covariance / model.noise_variance when the model file has both; for a file with a
    # covariance but no noise_variance, C0 = covariance * covariance_scale [1/rad^2]; the
    # default is 1/quantum^2 (quantum = 2 pi/3600 rad, about sigma^2 of the joint), 1 = as given
    covariance_scale: 328280.63500117435
    max_covariance_trace: 1.0e+06  # trace(C) is scaled back to this bound when it grows beyond
    # no update while |prediction error| <= dead_zone [rad]; default 1.5 encoder quanta (2 pi/3600)
    dead_zone: 0.0026179938779914945
    estimate_offset: false         # also estimate the constant term c (published as label c)
    project_gain_sign: true        # keep the sign of B(1) of the initial model
    max_prediction_error: 1.0      # a sample predicted worse than this is skipped [rad]
    # physically implausible samples, rejected before any arithmetic and kept out of the
    # regressor history: |angle| beyond max_abs_output [rad] (2 pi: more than a turn) and
    # |voltage - model.input_offset| beyond max_abs_input [V] (the valve takes 0..10 V)
    max_abs_output: 6.283185307179586
    max_abs_input: 10.0
    max_abs_parameter: 1.0e+06     # a coefficient beyond this: diverged, reset to the last good
    max_pole_radius: 1.0           # keep the roots of A inside this radius, in [0.1, 2]
