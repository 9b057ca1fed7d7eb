<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS settings for the ua2mdc_ros nodes (ua2mdc_ros.ros.node_helpers.bound_middleware_memory).

  rmw_fastrtps gives every reader and writer "preallocated with realloc" sample memory: a buffer
  grows to the largest message it has held and never shrinks, so one 100 MB message from a peer
  stays in a node's memory for good. Dynamic memory is given back once a sample is read.
  Every QoS the nodes set in code (reliability, durability, history, depth) still applies.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_reader profile_name="ua2mdc_reader" is_default_profile="true">
    <historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>
  </data_reader>
  <data_writer profile_name="ua2mdc_writer" is_default_profile="true">
    <historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>
  </data_writer>
</profiles>
