# Open-loop identification run: PRBS +-0.2 V around 5 V with 60 ms bits for 40 s. DESIGN.md's
# 50 ms bits (far better than one-sample bits) over 20 s left the heavy, stiff-friction, 4 bar
# plant's ringing mode unidentified (bench/bench_robustness.py, docs/robustness.md); a little
# more low-frequency excitation and twice the data find it. No controller; record the bag and
# run pam_identify on it.
scenario:
  name: prbs_identification
  description: "Open-loop PRBS 5 +- 0.2 V, 60 ms bits, 40 s, for identification"
  figure: '2'
  duration: 40.0
  seed: 1
  law: ''
  trajectory:
    mode: prbs
    prbs_offset: 5.0
    prbs_amplitude: 0.2
    prbs_bit_time: 0.06
    prbs_register_length: 10
    prbs_seed: 1
