# joint_sim: the simulated PAM joint (pam_sim/joint_sim_node.py). Every node and plant
# parameter with its default, unit and valid range; a value outside the range is refused at
# start (joint_sim exits with code 2) and at run time (set_parameters fails).
#   ros2 run pam_manipulator joint_sim --ros-args --params-file params/joint_sim.yaml
# Run-time changes: plant, mode, seed, joint_name, frame_id, start_* only at start; a pam.*,
# arx.* or disturbance.* change rebuilds the plant (at rest, schedule counting from then).
/**:
  ros__parameters:
    # -- node ---------------------------------------------------------------------------------
    # Lockstep runs: every other node sets use_sim_time: true; joint_sim itself needs it only
    # in realtime mode, where it then publishes /clock too (the simulator is the clock source).
    use_sim_time: false
    # plant model: the physical PAM joint or a linear ARX plant of known truth; one of pam, arx
    plant: pam
    # realtime: a wall-clock timer steps every Ts; lockstep: one step per valve_command after
    #   each published state, /clock published; one of realtime, lockstep
    mode: realtime
    # seed of the measurement noise (same seed, same commands: same run); >= 0, <= 2147483647
    seed: 0
    # no valid valve_command for this long (simulated time) puts the valve to its closed centre
    #   (5 V) [s]; > 0.0, <= 3600.0
    command_timeout: 0.2
    # lockstep: wall-clock wait for a valve_command before stepping with the last command held
    #   [s]; > 0.0, <= 3600.0
    lockstep_timeout: 1.0
    # lockstep: joint_states subscribers to wait for before the first state; >= 0, <= 1000
    start_subscribers: 1
    # lockstep: valve_command publishers to wait for before the first state; >= 0, <= 1000
    start_publishers: 1
    # lockstep: bag recorders to wait for before the first state: every topic joint_sim
    #   publishes (valve_applied, muscle_pressure/*, load_torque, ground_truth/joint_states,
    #   /clock) has this many subscribers matched, and valve_command this many besides
    #   joint_sim, so a recording has every message from t = 0; >= 0, <= 1000
    start_recorders: 0
    # lockstep: wall-clock time the start condition must hold before the first state (a peer
    #   in another process may see the match a little after joint_sim does, and miss sample 0;
    #   0 in one process) [s]; >= 0.0, <= 60.0
    start_settle: 0.2
    # simulated time after which the node stops stepping and reports finished (0: run until
    #   shut down) [s]; >= 0.0, <= 10000000.0
    duration: 0.0
    # JointState.name[0] of the simulated joint
    joint_name: pam_joint
    # header.frame_id of every stamped message
    frame_id: pam_joint_link
    # publish muscle_pressure/*, load_torque and ground_truth/joint_states on every n-th sample
    #   only (1: every Ts; they are ground truth for reports, no node of the loop reads them)
    #   [samples]; >= 1, <= 1000
    auxiliary_decimation: 1
    # -- plant: pam (PamJointPlant, pam_sim/plant.py) -----------------------------------------
    # sample period Ts; the valve voltage is held over it (DESIGN: 10 ms puts a least-squares
    #   ARX(2,2) fit where the paper's coefficients are) [s]; >= 0.0001, <= 1.0
    pam.sample_time: 0.01
    # fixed RK4 sub-steps per sample period (10 at Ts = 10 ms = 1 kHz, stable with the
    #   Lipschitz orifice law); >= 1, <= 10000
    pam.integration_steps: 10
    # valve voltage of the closed centre (FESTO MPYE-5: 5 V of 0-10 V) [V]; >= 0.0, <= 10.0
    pam.valve_centre_voltage: 5.0
    # voltage from the centre to full spool travel; the applied voltage saturates to centre ±
    #   this (MPYE-5: 0-10 V) [V]; >= 0.1, <= 10.0
    pam.valve_half_range: 5.0
    # effective C_d*A_max at full spool travel (DESIGN: 700 l/min valve in series with tubing)
    #   [m^2]; >= 1e-08, <= 0.0001
    pam.valve_area: 6.0e-06
    # centre leak area supply->muscle (DESIGN: with the exhaust leak it holds both muscles near
    #   2.5 bar gauge at 5 V) [m^2]; >= 0.0, <= 1e-05
    pam.leak_area_supply: 7.0e-08
    # centre leak area muscle->exhaust (DESIGN) [m^2]; >= 1e-10, <= 1e-05
    pam.leak_area_exhaust: 1.16e-07
    # absolute supply pressure (6 bar abs = 5 bar gauge: the muscles' 5.7 N*m torque of
    #   DESIGN's load figures; DESIGN also tries 4-6 bar) [Pa]; >= 150000.0, <= 1200000.0
    pam.supply_pressure: 600000.0
    # absolute exhaust (ambient) pressure, standard atmosphere [Pa]; >= 50000.0, <= 120000.0
    pam.atmospheric_pressure: 101325.0
    # ISO 6358 critical pressure ratio b (0.528: ideal nozzle, air); >= 0.05, <= 0.9
    pam.critical_pressure_ratio: 0.528
    # above this pressure ratio psi falls linearly to 0 so the flow is Lipschitz (DESIGN: RK4
    #   stability); >= 0.9, <= 0.9999
    pam.linear_pressure_ratio: 0.98
    # gamma of air; sets the choked flow function psi_c (0.685 for 1.4); >= 1.1, <= 1.67
    pam.heat_capacity_ratio: 1.4
    # polytropic exponent n of the chamber (DESIGN: 1.2, between isothermal 1 and adiabatic
    #   1.4); >= 1.0, <= 1.67
    pam.polytropic_index: 1.2
    # specific gas constant of air [J/(kg*K)]; >= 100.0, <= 5000.0
    pam.gas_constant: 287.0
    # air temperature, supply and chambers (DESIGN: 293 K) [K]; >= 200.0, <= 400.0
    pam.temperature: 293.0
    # tubing and fitting volume per muscle (DESIGN: about 12 cm^3) [m^3]; >= 1e-07, <= 0.001
    pam.dead_volume: 1.2e-05
    # rest radius r0 (MAS-10: 10 mm inner diameter) [m]; >= 0.001, <= 0.05
    pam.muscle_radius: 0.005
    # rest length L0 (MAS-10-N-220: 220 mm) [m]; >= 0.02, <= 2.0
    pam.muscle_length: 0.22
    # initial braid angle alpha0 (20.4 deg: 630 N at 6 bar gauge, MAS-10 data) [rad]; >=
    #   0.08726646259971647, <= 0.8726646259971648
    pam.braid_angle: 0.3560471674068432
    # Tondu-Lopez k (1.54: zero force at 25 % contraction, MAS-10 data); >= 1.0, <= 3.0
    pam.braid_correction: 1.54
    # contraction eps0 of both muscles at theta = 0 (DESIGN); >= 0.0, <= 0.2
    pam.pre_contraction: 0.1
    # pulley radius R (DESIGN: 20 mm) [m]; >= 0.001, <= 0.2
    pam.pulley_radius: 0.02
    # joint inertia J with the arm (DESIGN: gives the 2.5 Hz mode) [kg*m^2]; > 0.0, <= 10.0
    pam.inertia: 0.03
    # viscous damping b_v (DESIGN: zeta about 0.17 on the 2.5 Hz mode) [N*m*s/rad]; >= 0.0, <=
    #   100.0
    pam.viscous_damping: 0.15
    # m*g*l of the arm: gravity torque at theta = 90 deg (0: horizontal joint, gravity off by
    #   default) [N*m]; >= -100.0, <= 100.0
    pam.gravity_torque: 0.0
    # soft end stops at +- this angle (DESIGN: near +-60 deg) [rad]; >= 0.08726646259971647, <=
    #   1.5707963267948966
    pam.endstop_angle: 1.0471975511965976
    # end-stop spring (holds the full 5.7 N*m muscle torque within 0.4 deg) [N*m/rad]; >= 1.0,
    #   <= 100000.0
    pam.endstop_stiffness: 1000.0
    # Hunt-Crossley end-stop damping c: T = d*(k + c*omega), pushing only, so the contact force
    #   is continuous (zeta about 0.5 at 1 deg penetration) [N*m*s/rad^2]; >= 0.0, <= 100000.0
    pam.endstop_damping: 300.0
    # pressure-independent braid friction f0 per muscle (DESIGN: about 1 N) [N]; >= 0.0, <=
    #   1000.0
    pam.friction_force: 1.0
    # friction per unit of pressure force h (DESIGN: 0.25, about a 7 deg loop over +-25 deg);
    #   >= 0.0, <= 5.0
    pam.friction_pressure_gain: 0.25
    # Dahl presliding displacement delta (DESIGN: 0.5 deg) [rad]; >= 1.7453292519943296e-05, <=
    #   0.3490658503988659
    pam.hysteresis_width: 0.008726646259971648
    # encoder lines per revolution (DESIGN: 3600 = 0.1 deg single edge) [pulses/rev]; >= 1, <=
    #   10000000
    pam.encoder_pulses: 3600
    # count all four quadrature edges (0.025 deg at 3600 pulses)
    pam.encoder_quadrature: false
    # standard deviation of Gaussian noise added to the quantised angle (DESIGN: 0.02 deg in
    #   the closed-loop trials) [rad]; >= 0.0, <= 0.1
    pam.noise_std: 0.00034906585039886593
    # -- plant: arx (ArxPlant, pam_sim/arx_plant.py; used with plant: arx) ---------------------
    # a1..a_na of A(q^-1) (default: the paper's MGA model, Table 1); >= -10.0, <= 10.0
    arx.a: [-1.953, 0.9532]
    # b1..b_nb of B(q^-1) (default: the paper's MGA model, Table 1) [rad/V]; >= -10.0, <= 10.0
    arx.b: [3.0e-05, 0.00019]
    # extra dead time d beyond the one-sample lag of b1 (eq. 8) [samples]; >= 0, <= 100
    arx.delay: 0
    # A acts on the increments Δy (integrator-constrained CARIMA-like form)
    arx.integrator: false
    # constant term c added every sample (eq. 8 with an offset) [rad]; >= -1.0, <= 1.0
    arx.offset: 0.0
    # standard deviation of white noise on the reported output (not fed back) [rad]; >= 0.0, <=
    #   1.0
    arx.noise_std: 0.0
    # sample period Ts [s]; >= 0.0001, <= 1.0
    arx.sample_time: 0.01
    # operating point subtracted from the valve voltage: u = voltage - this [V]; >= 0.0, <=
    #   10.0
    arx.input_offset: 5.0
    # lower saturation of the applied voltage (valve range) [V]; >= 0.0, <= 10.0
    arx.voltage_min: 0.0
    # upper saturation of the applied voltage (valve range) [V]; >= 0.0, <= 10.0
    arx.voltage_max: 10.0
    # a load torque T acts as an input deviation -gain*T (0.05: roughly the voltage offset that
    #   holds a load on the PAM plant) [V/(N*m)]; >= -10.0, <= 10.0
    arx.load_input_gain: 0.05
    # -- disturbance schedule (pam_sim/disturbances.py), parallel arrays -------------------------
    # Leave an array out for none ([] does not type in a ROS parameter file). Example: a 1.2 N*m
    # load step at 10 s for 5 s, ramped over 0.1 s, and the payload inertia doubling at 15 s:
    #   disturbance.load_times: [10.0]
    #   disturbance.load_torques: [1.2]
    #   disturbance.load_durations: [5.0]     # .inf: until the end; leave out: all permanent
    #   disturbance.load_ramps: [0.1]         # leave out: all steps
    #   disturbance.change_times: [15.0]
    #   disturbance.change_names: [inertia]   # a numeric field of the selected plant
    #   disturbance.change_values: [0.06]
    # extra load torque present from t = 0 [N*m]
    disturbance.permanent_load: 0.0
