<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ua2mdc_ros</name>
  <version>0.1.0</version>
  <description>
    Risk-aware, uncertainty-aware reinforcement learning (UA2-MDC: a noisy actor with multiple
    distributional critics) for ROS 2 vehicles, with a windy Lunar Lander simulator bridge and
    DDPG / TD3 baselines.
  </description>
  <maintainer email="maintainers@ua2mdc-ros.org">ua2mdc_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <!-- rosdistro keys: python3-torch is the distribution's CPU build (apt on Ubuntu 24.04);
       python3-pytorch-pip would pip-install a multi-GB CUDA build. gymnasium has a pip key
       only, and Box2D none: `pip install "gymnasium[box2d]"` (requirements.txt pins both). -->
  <exec_depend>python3-torch</exec_depend>
  <exec_depend>python3-gymnasium-pip</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
