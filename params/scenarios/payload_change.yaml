# A payload that doubles the inertia at t = 10 s (0.03 -> 0.06 kg·m²) during sine tracking:
# the adaptive law should stay stable where the same law on a fixed model does not.
scenario:
  name: payload_change
  description: "Sine 20 deg at 0.5 Hz, inertia doubles at t = 10 s"
  figure: ''
  duration: 20.0
  seed: 1
  law: gpc
  trajectory:
    mode: sine
    sine_amplitude: 0.349066
    sine_frequency: 0.5
  disturbance:
    change_times: [10.0]
    change_names: [inertia]
    change_values: [0.06]
  plant:
    inertia: 0.03
