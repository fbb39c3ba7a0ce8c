# Open-loop identification run: PRBS +-0.2 V around 5 V with 50 ms bits for 20 s (DESIGN.md:
# far better than one-sample bits). No controller; record the bag and run pam_identify on it.
scenario:
  name: prbs_identification
  description: "Open-loop PRBS 5 +- 0.2 V, 50 ms bits, 20 s, for identification"
  figure: '2'
  duration: 20.0
  seed: 1
  law: ''
  trajectory:
    mode: prbs
    prbs_offset: 5.0
    prbs_amplitude: 0.2
    prbs_bit_time: 0.05
    prbs_register_length: 10
    prbs_seed: 1
