# The simulated brakes of these bags (rms_make_brake_tests); N m.
config: srms_32k.yaml
joint_names: [shoulder_yaw, shoulder_pitch, elbow_pitch, wrist_pitch, wrist_yaw, wrist_roll]
brake_torques: [732.55, 901.6, 491.55, 297.86, 264.14, 317.53]
factors: [0.91, 1.12, 0.87, 1.06, 0.94, 1.13]
seed: 1
noise: {encoder_step_rad: 9.587379924285257e-05, rate_noise_rad_s: 2.0e-05, stamp_error_s: 0.002,
  drop: 0.02, velocities: true}
brakes_at_s: 1.0
stops:
- bag: stop_1
  joints_deg: [-90.0, 90.0, -71.0, 0.0, 0.0, 0.0]
  rates_deg_s: [0.2, 0, 0, 0, 0, 0]
  why: shoulder_yaw; its deceleration drags wrist_yaw past its brake
- bag: stop_2
  joints_deg: [-90.0, 80.0, -60.0, 10.0, 0.0, 0.0]
  rates_deg_s: [0, 0.7, -0.08, 0, 0, 0]
  why: shoulder_pitch; it drags elbow_pitch (from -0.08 deg/s) into a long slip
- bag: stop_3
  joints_deg: [-80.0, 90.0, -71.0, 0.0, 10.0, 0.0]
  rates_deg_s: [0, 0, 0.15, 0.1, 0, 0]
  why: elbow_pitch, and wrist_pitch for 0.5 s
- bag: stop_4
  joints_deg: [-90.0, 95.0, -80.0, -10.0, 0.0, 20.0]
  rates_deg_s: [0, 0, 0, 1.2, 0, 0]
  why: wrist_pitch; it drags elbow_pitch into a long slip
- bag: stop_5
  joints_deg: [-95.0, 90.0, -71.0, 0.0, -15.0, 0.0]
  rates_deg_s: [0.03, 0, 0, 0, 0.14, 0]
  why: wrist_yaw, and shoulder_yaw for 0.4 s
- bag: stop_6
  joints_deg: [-90.0, 85.0, -65.0, 5.0, 5.0, -20.0]
  rates_deg_s: [0, 0, 0, 0, 0.05, 0.22]
  why: wrist_roll, and wrist_yaw for 0.9 s
