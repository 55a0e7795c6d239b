<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rms_rate_governor</name>
  <version>0.1.0</version>
  <description>
    Payload rate governor for zero-g manipulators: scales or clips hand-controller twists to the
    highest speed from which the joint brakes can stop the payload within the allowed travel
    (Ross and McDermott's algorithm), on the Shuttle RMS or any serial arm given by a URDF.
  </description>
  <maintainer email="rms-rate-governor@example.com">rms_rate_governor developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- rosdep keys whose installer is pip -->
  <exec_depend>python3-mujoco-pip</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- From pip, as rosdep has no key for them: dask and distributed (rms_brake_sim schedules
       its runs on dask.distributed, sim/engine.py). docs/testing.md, "The colcon route", gives
       the pip install line; test/test_dependencies.py checks that it names both. -->

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>launch_testing</test_depend>
  <test_depend>launch_testing_ros</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
