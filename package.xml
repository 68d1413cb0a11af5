<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>exca_funnel_control</name>
  <version>0.1.0</version>
  <description>
    Adaptive funnel controller (backstepping with RBF neural-network estimation)
    for the boom, arm and bucket of a hydraulic excavator, with a simulated
    hydraulic plant (exca_plant_sim) and an offline evaluation tool (exca_eval).
  </description>
  <maintainer email="maintainers@users.noreply.excafunnelcontrol.example">Excafunnelcontrol maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every key below resolves with rosdep on Jazzy: the ROS packages are released in
       rosdistro's jazzy/distribution.yaml, the python3-* keys are in rosdep/python.yaml
       (both checked against ros/rosdistro of 2026-08-22). The same libraries come from
       PyPI in a pip-only set-up (requirements.txt). -->

  <!-- ROS client library and the interfaces the two nodes use. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>

  <!-- Maths, model and configuration (ros-jazzy-pinocchio is the ROS release of pin;
       python3-numba compiles the plant's substeps, exca_plant_sim/kernels.py). -->
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <!-- exca_eval: figures, progress bars, machine figures of the bench, the demo's rosbag2
       recording. rosbags has no system package: its key installs it with pip (fine from
       source, not for a bloom release). dask/distributed (campaign's scheduler option)
       have no rosdep key: they are an optional extra of setup.py, `pip install .[dask]`. -->
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-psutil</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>

  <!-- The launch files (launch/*.launch.py) and their optional visualisation. -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ros2launch</exec_depend>
  <exec_depend>robot_state_publisher</exec_depend>
  <exec_depend>rviz2</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
