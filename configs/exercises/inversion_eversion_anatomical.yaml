# Inversion / eversion about the patient's subtalar axis (angles: anatomical), about the
# ankle centre (pivot: ankle). The subtalar axis is oblique (Inman's means: 42 deg above the
# horizontal, 23 deg medial), so the foot's inversion comes with adduction and plantarflexion;
# the platform cannot turn about the vertical, and the plan reports how close it comes
# (report.json: foot_orientation). Poses are [z m, inversion rad, plantarflexion rad] for
# either foot.
name: inversion_eversion_anatomical
description: Two cycles between 8.6 deg eversion and 20 deg inversion about the subtalar axis.
robot: paper
patient: default
mode: shaped
pivot: ankle
angles: anatomical
reference:
  type: sequence
  parts:
    - type: ramp
      duration: 1.0           # s
      to: [0.0, 0.1, 0.0]     # z m, inversion rad, plantarflexion rad
    - type: sine
      center: [0.0, 0.1, 0.0]
      amplitude: [0.0, 0.25, 0.0]  # from 0.15 rad (8.6 deg) eversion to 0.35 rad (20 deg) inversion
      period: 3.0             # s
      cycles: 2
      fade: 0.75              # s
    - type: ramp
      duration: 1.0
      to: [0.0, 0.0, 0.0]
rest:
  start: 0.5                  # s
  end: 0.5                    # s
speed_limit: 1.0              # rad/s
