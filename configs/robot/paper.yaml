# The 3-PRS ankle rehabilitation robot of the source paper (Table 1), in SI units.
# Limits marked "assumption" are not given by the paper: they are sensible values for a
# ball-screw ankle robot of this size and should be replaced by the real hardware's data.
name: paper
geometry:
  platform_radius: 0.150   # r, m: spherical-joint circle on the platform
  base_radius: 0.250       # R, m: rail circle on the base
  link_length: 0.250       # L, m
masses:
  platform: 5.514          # m_N, kg (centroid at the platform centre O2)
  link: 0.624              # m_L, kg, each link (uniform)
  slider: 0.22             # m_h, kg, each slider
inertias:
  link: 1.150e-3                          # J_L, kg m^2, about the link centroid, revolute axis
  platform: [3.110e-3, 3.110e-3, 6.200e-3]  # Jx, Jy, Jz, kg m^2, about O2 in the platform frame
gravity: 9.81              # m/s^2, along -z
limits:
  force_min: -250.0        # N, assumption (ball-screw thrust, pulling down)
  force_max: 250.0         # N, assumption (ball-screw thrust, pushing up)
  stroke_min: 0.100        # m, assumption: lowest slider height H (home is 0.2291 m)
  stroke_max: 0.350        # m, assumption: highest slider height H
  slider_velocity: 0.25    # m/s, assumption
  slider_acceleration: 3.0 # m/s^2, assumption
  slider_jerk: 60.0        # m/s^3, assumption
  platform_speed: 3.0      # rad/s, assumption: largest platform angular speed |omega|
  link_angle_max: 1.0      # rad, assumption: largest link angle theta to its rail (home 0.4115)
  spherical_cone: 0.8      # rad, assumption: ball-joint cone half-angle (home 0.4115)
  condition_max: 20.0      # assumption: largest condition number of dH/dq in SI units (home 9.43)
drive:                     # all assumptions: the paper gives no drive data
  screw_lead: 0.010        # m/rev, ball-screw lead
  motor_inertia: 1.8e-5    # kg m^2, rotor of a 200 W class servo motor
  screw_inertia: 0.8e-5    # kg m^2, screw and coupling
  viscous_friction: 40.0   # N s/m, screw and guide, referred to the slider
  coulomb_friction: 0.0    # N, dry friction of screw and guide at the slider (none known: identify it)
  force_limit: 300.0       # N, peak thrust (current limit x force constant)
  control_rate: 1000.0     # Hz, servo loop and setpoint rate
  sensor_rate: 1000.0      # Hz, encoder sampling
