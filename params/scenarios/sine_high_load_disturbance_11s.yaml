# Figure 14: sine with a permanent high load and an external disturbance at t = 11 s.
# Permanent load 1.5 N·m (about a quarter of the muscles' torque) from t = 0.
scenario:
  name: sine_high_load_disturbance_11s
  description: "Sine 20 deg at 0.5 Hz under a permanent 1.5 N·m load, 0.8 N·m more for 1 s at t = 11 s (paper Figure 14)"
  figure: '14'
  duration: 20.0
  seed: 1
  law: gpc
  trajectory:
    mode: sine
    sine_amplitude: 0.349066
    sine_frequency: 0.5
  disturbance:
    permanent_load: 1.5
    load_times: [11.0]
    load_torques: [0.8]
    load_durations: [1.0]
    load_ramps: [0.02]
