<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tactile</name>
  <version>0.1.0</version>
  <description>
    The tactile inference daemon as a ROS 2 package, so that `ros2 run tactile tactile run`
    finds it: an ament_cmake package that installs the Rust binary (built by cargo, or a
    prebuilt one given with -DTACTILE_BINARY=PATH) to lib/tactile/tactile, and its launch file
    to share/tactile/launch.
  </description>
  <maintainer email="tactile@example.com">tactile developers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>

  <!-- The daemon speaks DDS itself (its own CDR); it needs no ROS library at run time. Its
       message package is listed so that workspaces build and install them together. -->
  <exec_depend>tactile_msgs</exec_depend>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
