# Figure 11: sine 20 deg at 0.5 Hz with an external disturbance injected at t = 11 s.
# The paper gives no magnitude: here a 0.8 N·m load (14 % of the muscles' torque) for 1 s.
scenario:
  name: sine_disturbance_11s
  description: "Sine 20 deg at 0.5 Hz, 0.8 N·m load for 1 s at t = 11 s (paper Figure 11)"
  figure: '11'
  duration: 20.0
  seed: 1
  law: gpc
  trajectory:
    mode: sine
    sine_amplitude: 0.349066
    sine_frequency: 0.5
  disturbance:
    load_times: [11.0]
    load_torques: [0.8]
    load_durations: [1.0]
    load_ramps: [0.02]
