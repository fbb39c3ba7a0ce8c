<?xml version="1.0"?>
<!--
  The self-tuning loop in real time, one process per node (the loop of README "The loop"):

    ros2 launch pam_manipulator pam_loop.launch.xml
    ros2 launch pam_manipulator pam_loop.launch.xml law:=pid trajectory:=sine
    ros2 launch pam_manipulator pam_loop.launch.xml model:=$HOME/arx_integrator.yaml record:=true
    ros2 launch pam_manipulator pam_loop.launch.xml simulate:=false start_held:=true  # real joint

  simulate:=true: joint_sim is the joint and, in realtime mode, the clock (/clock) that every
  other node follows. simulate:=false: the joint's own driver publishes joint_states and
  valve_applied and takes valve_command (msg_conventions.md), on the system clock.
  Every node reads its parameter file from params_dir first; what the arguments set comes after
  it and wins. `ros2 launch pam_manipulator pam_loop.launch.xml -s` lists the arguments.
-->
<launch>
  <arg name="law" default="gpc"
       description="control law of mvc_controller: gpc (the default self-tuning law), mvc (the paper's MVC, refusing to cancel an unstable zero of B) or pid (the baseline)">
    <choice value="gpc"/>
    <choice value="mvc"/>
    <choice value="pid"/>
  </arg>
  <arg name="adaptive" default="true"
       description="true: the controller follows mrls_estimator's arx_params; false: it keeps the model file's fixed model">
    <choice value="true"/>
    <choice value="false"/>
  </arg>
  <arg name="trajectory" default="ladder"
       description="trajectory_generator mode: ladder (the paper's steps at 5, 10, 15 s), sine, step or waypoints (their parameters in params_dir/trajectory_generator.yaml)">
    <choice value="ladder"/>
    <choice value="sine"/>
    <choice value="step"/>
    <choice value="waypoints"/>
  </arg>
  <arg name="model" default="$(find-pkg-share pam_manipulator)/params/models/sim_joint_gpc.yaml"
       description="model file read by mrls_estimator and mvc_controller (pam_identify --out); the default is the simulated joint's. A path that is not a file is dropped by launch with a warning, and both nodes then say they run without one"/>
  <arg name="params_dir" default="$(find-pkg-share pam_manipulator)/params"
       description="folder of the nodes' parameter files, NODE.yaml as in the package's params/"/>
  <arg name="namespace" default=""
       description="namespace of every node and topic of the loop (/clock stays global)"/>
  <arg name="simulate" default="true"
       description="true: start joint_sim (realtime) and run on its simulated clock, the launch ending if it ends; false: the real joint's driver speaks the same topics, system clock">
    <choice value="true"/>
    <choice value="false"/>
  </arg>
  <arg name="record" default="false"
       description="true: bag_recorder records the loop's topics into bag_UNIXTIME in the working directory">
    <choice value="true"/>
    <choice value="false"/>
  </arg>
  <arg name="start_held" default="false"
       description="true: mvc_controller starts holding the valve at 5 V until a call of its ~/hold service with data false releases it (a first start on the real joint)">
    <choice value="true"/>
    <choice value="false"/>
  </arg>
  <arg name="sigkill_timeout" default="15.0"
       description="seconds launch waits after its SIGTERM (sent 5 s after SIGINT) before it sends SIGKILL to what still runs (read by launch itself: room for the recorder to take what is on its way and close its bag)"/>

  <node pkg="pam_manipulator" exec="joint_sim" name="joint_sim" namespace="$(var namespace)"
        output="screen" on_exit="shutdown" if="$(var simulate)">
    <param from="$(var params_dir)/joint_sim.yaml"/>
    <param name="mode" value="realtime"/>
    <param name="use_sim_time" value="true"/>
  </node>

  <node pkg="pam_manipulator" exec="mrls_estimator" name="mrls_estimator"
        namespace="$(var namespace)" output="screen">
    <param from="$(var params_dir)/mrls_estimator.yaml"/>
    <param from="$(var model)"/>
    <param name="use_sim_time" value="$(var simulate)"/>
  </node>

  <node pkg="pam_manipulator" exec="mvc_controller" name="mvc_controller"
        namespace="$(var namespace)" output="screen">
    <param from="$(var params_dir)/mvc_controller.yaml"/>
    <param from="$(var model)"/>
    <param name="law" value="$(var law)"/>
    <param name="adaptive" value="$(var adaptive)"/>
    <param name="start_held" value="$(var start_held)"/>
    <param name="use_sim_time" value="$(var simulate)"/>
  </node>

  <node pkg="pam_manipulator" exec="trajectory_generator" name="trajectory_generator"
        namespace="$(var namespace)" output="screen">
    <param from="$(var params_dir)/trajectory_generator.yaml"/>
    <param name="mode" value="$(var trajectory)"/>
    <param name="use_sim_time" value="$(var simulate)"/>
  </node>

  <node pkg="pam_manipulator" exec="bag_recorder" name="bag_recorder"
        namespace="$(var namespace)" output="screen" if="$(var record)">
    <param from="$(var params_dir)/bag_recorder.yaml"/>
    <param name="use_sim_time" value="$(var simulate)"/>
  </node>
</launch>
