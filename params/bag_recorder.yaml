# bag_recorder: record the loop's topics into a rosbag2 directory (rosbags Writer, raw CDR).
# ros2 run pam_manipulator bag_recorder --ros-args --params-file params/bag_recorder.yaml
# (every parameter is read only once the node runs; see msg_conventions.md "bag_recorder").
/**:
  ros__parameters:
    # Topics always recorded (relative names resolve in the node's namespace).
    topics: [joint_states, valve_command, valve_applied, reference, arx_params]
    # Message types parallel to `topics` (pkg/msg/Name); leave it out to discover each type
    # from the graph as soon as a publisher appears. An empty entry means "discover" too.
    # types: [sensor_msgs/msg/JointState, std_msgs/msg/Float64, std_msgs/msg/Float64,
    #         sensor_msgs/msg/JointState, std_msgs/msg/Float64MultiArray]
    # Recorded too when some node publishes them (types always discovered).
    optional_topics: [muscle_pressure/agonist, muscle_pressure/antagonist, load_torque,
                      ground_truth/joint_states, mrls_diagnostics, controller_diagnostics]
    # Bag directory to create; it must not exist. Empty: bag_<unix time> in the working dir.
    output: ''
    # Storage plugin: mcap (the Jazzy default of `ros2 bag`) or sqlite3.
    storage: mcap
    # How often the graph is searched for topics not yet subscribed [s].
    discovery_period: 0.2
    # What is recorded reaches the disk at most this long after it arrived (mcap chunk closed,
    # sqlite3 transaction committed): the most a SIGKILL or a power loss can cost [s, wall
    # clock, 0.01..60]. `pam_identify reindex BAG` then makes such a bag complete.
    flush_period: 1.0
    # Log time of each message: publish (when its publisher sent it, the DDS source timestamp;
    # under use_sim_time the simulated time /clock held then, so a recorder falling behind
    # shifts nothing) or receive (this node's clock when it takes the message, as rosbag2;
    # for publishers on hosts whose clocks are not synchronised).
    log_time: publish
    # Lockstep runs: log times follow the simulated /clock, like the joint_sim stamps.
    use_sim_time: false
