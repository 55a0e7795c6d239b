# Shuttle RMS carrying the paper's 32,000 lbm payload: a homogeneous cylinder 15 ft in
# diameter and 60 ft long, grappled on its side at the midpoint (srms-model.md).
# Nominal limits are the paper's "old" constant limits for this payload (0.153 ft/s, 0.498 deg/s).
rate_governor:
  ros__parameters:
    joint_names: [shoulder_yaw, shoulder_pitch, elbow_pitch, wrist_pitch, wrist_yaw, wrist_roll]
    base_frame: orbiter
    tool_frame: ee_tip
    command_frame: orbiter_body
    mode: full_deflection
    # Brake slip torques fitted to the paper's translational tables [N m].
    brake_torques: [805.0, 805.0, 565.0, 281.0, 281.0, 281.0]
    stop_distance: 0.6096                      # 2 ft [m]
    stop_angle: 0.17453292519943295            # 10 deg [rad]
    # Orbiter, 220,000 lbm; CG (1090, 0, 375) in, structural frame.
    base_mass: 99790.32
    base_com: [27.686, 0.0, 9.525]
    base_inertia: [1070000.0, 0.0, 0.0, 7800000.0, 0.0, 8190000.0]
    payload_mass: 14514.95584
    payload_com: [2.286, 0.0, 0.0]
    payload_inertia: [423508.106443, 0.0, 0.0, 37926.099084, 0.0, 423508.106443]
    nominal_linear_speed: 0.0466344             # 0.153 ft/s [m/s]
    nominal_angular_speed: 0.00869174           # 0.498 deg/s [rad/s]
    max_linear_speed: 0.6096                   # 2.0 ft/s [m/s]
    max_angular_speed: 0.083077                # 4.76 deg/s [rad/s]
    # SRMS coarse joint rates 1.27, 1.27, 1.78, 2.64, 2.64, 2.64 deg/s [rad/s].
    joint_rate_limits: [0.022166, 0.022166, 0.031067, 0.046077, 0.046077, 0.046077]
    joint_state_timeout: 0.5
    command_timeout: 0.25
