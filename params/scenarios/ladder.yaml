# The paper's ladder run (Figure 10): 0 -> 10 -> 20 -> 30 deg at t = 5, 10, 15 s, 20 s long.
# Angles in rad (10 deg = 0.174533 rad).
scenario:
  name: ladder
  description: "Ladder 0 -> 10 -> 20 -> 30 deg at t = 5, 10, 15 s (paper Figure 10)"
  figure: '10'
  duration: 20.0
  seed: 1
  law: gpc
  trajectory:
    mode: ladder
    ladder_step_times: [5.0, 10.0, 15.0]
    ladder_step_height: 0.174533
