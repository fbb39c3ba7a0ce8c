# Figure 13(b): sine 20 deg at 0.5 Hz with external disturbances at t = 5 s and t = 11 s.
scenario:
  name: sine_disturbances_5s_11s
  description: "Sine 20 deg at 0.5 Hz, 0.8 N·m loads for 1 s at t = 5 s and 11 s (paper Figure 13b)"
  figure: '13b'
  duration: 20.0
  seed: 1
  law: gpc
  trajectory:
    mode: sine
    sine_amplitude: 0.349066
    sine_frequency: 0.5
  disturbance:
    load_times: [5.0, 11.0]
    load_torques: [0.8, 0.8]
    load_durations: [1.0, 1.0]
    load_ramps: [0.02, 0.02]
