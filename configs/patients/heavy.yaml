# A heavier patient (right foot) in a walking boot with a stiff ankle: SI units, angles in
# degrees (the _deg keys). The same exercises load the actuators more. Replace with the
# patient's own measurements.
name: heavy
side: right                 # right foot: inversion is alpha > 0, plantarflexion beta > 0
payload:                    # foot and walking boot, fixed on the platform
  mass: 3.5                 # kg (foot of a 110 kg patient ~1.5 kg, plus a 2 kg boot)
  centroid: [0.05, 0.0, 0.07]   # m, platform frame: ahead of and above the platform centre
  inertia: [0.004, 0.018, 0.016]  # kg m^2, about the centroid (Ixx, Iyy, Izz)
ankle:
  centre: [0.0, 0.0, 0.09]   # m, ankle joint centre in the platform frame (x toes, y medial, z up)
  stiffness: [15.0, 30.0]   # N m/rad, passive, about x (inversion/eversion) and y (dorsi/plantar)
  damping: [0.3, 0.6]       # N m s/rad, passive, about x and y
range_of_motion:            # a stiffer ankle than the literature's defaults, deg
  dorsiflexion_deg: 15      # 0.261799 rad
  plantarflexion_deg: 40    # 0.698132 rad
  inversion_deg: 30         # 0.523599 rad
  eversion_deg: 15          # 0.261799 rad
  working_fraction: 0.8     # the therapist works within 80 % of the range
