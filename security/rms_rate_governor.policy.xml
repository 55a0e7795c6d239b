<?xml version="1.0" encoding="UTF-8"?>
<!--
  SROS2 access-control policy for a governed teleop graph (docs/security.md). Turn it into
  signed permissions with `ros2 security create_permission KEYSTORE ENCLAVE THIS_FILE` for each
  enclave below. Four roles:
    rate_governor  the governor itself: reads joint states and ~/cmd_in, publishes its outputs,
                   answers its parameter services;
    operator       the one command source (a twist_mux, or the hand controller's driver):
                   publishes /rate_governor/cmd_in and nothing the governor publishes;
    tuner          may set the governor's parameters (with tuning:=open) and read them;
    monitor        reads what the governor publishes and its parameters, changes nothing.
  Names are for the governor at /rate_governor; under a namespace, prefix every absolute name.
  Each role's own node answers its parameter and type-description services (the ~/ names, which
  resolve with the profile's node name: give it the name of the role's node). The operator's
  twist_mux also reads its input and lock topics: add them to its profile.
  test_safety_node.py checks that the rate_governor profile grants exactly what the running
  node uses, that only the tuner may set parameters and only the operator publish cmd_in. No
  test here runs SROS2 (PyPI's Fast DDS has no security plugins: docs/security.md).
-->
<policy version="0.2.0">
  <enclaves>
    <enclave path="/rms_rate_governor/rate_governor">
      <profiles>
        <profile ns="/" node="rate_governor">
          <topics subscribe="ALLOW">
            <topic>/joint_states</topic>
            <topic>/rate_governor/cmd_in</topic>
            <topic>/clock</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>/rate_governor/cmd_out</topic>
            <topic>/rate_governor/max_safe_twist</topic>
            <topic>/rate_governor/stop_margin</topic>
            <topic>/rate_governor/markers</topic>
            <topic>/rate_governor/safety_config</topic>
            <topic>/diagnostics</topic>
            <topic>/robot_description</topic>
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
          </topics>
          <services reply="ALLOW">
            <service>/rate_governor/describe_parameters</service>
            <service>/rate_governor/get_parameter_types</service>
            <service>/rate_governor/get_parameters</service>
            <service>/rate_governor/list_parameters</service>
            <service>/rate_governor/set_parameters</service>
            <service>/rate_governor/set_parameters_atomically</service>
            <service>/rate_governor/get_type_description</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/rms_rate_governor/operator">
      <profiles>
        <profile ns="/" node="twist_mux">
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>~/get_type_description</service>
          </services>
          <topics publish="ALLOW">
            <topic>/rate_governor/cmd_in</topic>
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/diagnostics</topic>
            <topic>/rate_governor/max_safe_twist</topic>
          </topics>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/rms_rate_governor/tuner">
      <profiles>
        <profile ns="/" node="tuner">
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>~/get_type_description</service>
          </services>
          <services request="ALLOW">
            <service>/rate_governor/describe_parameters</service>
            <service>/rate_governor/get_parameter_types</service>
            <service>/rate_governor/get_parameters</service>
            <service>/rate_governor/list_parameters</service>
            <service>/rate_governor/set_parameters</service>
            <service>/rate_governor/set_parameters_atomically</service>
          </services>
          <topics subscribe="ALLOW">
            <topic>/rate_governor/safety_config</topic>
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
          </topics>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/rms_rate_governor/monitor">
      <profiles>
        <profile ns="/" node="monitor">
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>~/get_type_description</service>
          </services>
          <services request="ALLOW">
            <service>/rate_governor/describe_parameters</service>
            <service>/rate_governor/get_parameter_types</service>
            <service>/rate_governor/get_parameters</service>
            <service>/rate_governor/list_parameters</service>
          </services>
          <topics subscribe="ALLOW">
            <topic>/rate_governor/cmd_out</topic>
            <topic>/rate_governor/max_safe_twist</topic>
            <topic>/rate_governor/stop_margin</topic>
            <topic>/rate_governor/markers</topic>
            <topic>/rate_governor/safety_config</topic>
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
          </topics>
        </profile>
      </profiles>
    </enclave>
  </enclaves>
</policy>
