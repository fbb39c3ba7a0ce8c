# The paper's sinusoidal run (Figure 11, without its disturbance): 20 deg at 0.5 Hz, 20 s.
scenario:
  name: sine
  description: "Sine 20 deg at 0.5 Hz (paper Figure 11 without the disturbance)"
  figure: '11'
  duration: 20.0
  seed: 1
  law: gpc
  trajectory:
    mode: sine
    sine_amplitude: 0.349066
    sine_frequency: 0.5
