# A default adult patient (right foot): SI units, angles in degrees (the _deg keys). Values are
# typical literature figures for planning; replace them with the patient's own measurements.
name: default
side: right                 # right foot: inversion is alpha > 0, plantarflexion beta > 0
payload:                    # foot and shoe, fixed on the platform
  mass: 1.5                 # kg (foot ~1.4 % of a 80 kg body mass, plus a light shoe)
  centroid: [0.04, 0.0, 0.05]   # m, platform frame: ahead of and above the platform centre
  inertia: [0.0012, 0.0065, 0.0060]  # kg m^2, about the centroid (Ixx, Iyy, Izz)
ankle:
  centre: [0.0, 0.0, 0.08]   # m, ankle joint centre in the platform frame (x toes, y medial, z up)
  stiffness: [5.0, 10.0]    # N m/rad, passive, about x (inversion/eversion) and y (dorsi/plantar)
  damping: [0.1, 0.2]       # N m s/rad, passive, about x and y
  # axes: {}                # the talocrural and subtalar axes (Inman's means: docs/ankle.md);
  #                         # with them, sessions move about these anatomical axes
range_of_motion:            # anatomical limits (literature), deg
  dorsiflexion_deg: 20      # 0.349066 rad
  plantarflexion_deg: 50    # 0.872665 rad
  inversion_deg: 35         # 0.610865 rad
  eversion_deg: 15          # 0.261799 rad
  working_fraction: 0.8     # the therapist works within 80 % of the range
