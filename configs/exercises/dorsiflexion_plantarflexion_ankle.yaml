# Dorsiflexion / plantarflexion about the patient's ankle centre (pivot: ankle): the same
# motion as dorsiflexion_plantarflexion, but the platform rises and sinks with the tilt so
# that the ankle centre keeps its height. Its forward-backward drag remains (docs/ankle.md).
name: dorsiflexion_plantarflexion_ankle
description: Three slow cycles between 11.5 deg dorsiflexion and 23 deg plantarflexion about the ankle centre.
robot: paper
patient: default
mode: shaped
pivot: ankle                  # the reference's z is the ankle centre's height offset (here 0)
reference:
  type: sequence
  parts:
    - type: ramp              # home -> centre of the oscillation
      duration: 1.0           # s
      to: [0.0, 0.0, 0.1]     # z m (ankle height offset), alpha rad, beta rad
    - type: sine
      center: [0.0, 0.0, 0.1]
      amplitude: [0.0, 0.0, 0.3]  # beta from -0.2 rad (11.5 deg dorsi) to 0.4 rad (23 deg plantar)
      period: 4.0             # s
      cycles: 3
      fade: 1.0               # s
    - type: ramp              # back home
      duration: 1.0
      to: [0.0, 0.0, 0.0]
repetitions: 1
rest:
  start: 0.5                  # s
  end: 0.5                    # s
speed_limit: 1.0              # rad/s
limits:
  ankle_misalignment_max: 0.03  # m: the ankle centre stays within 30 mm of its place
