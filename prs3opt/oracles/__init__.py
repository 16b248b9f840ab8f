"""Independent references: what the tests and the validation check the model and the plans
against, sharing no code with what they check.

- :mod:`~prs3opt.oracles.prototype`: the MuJoCo virtual prototype (the paper's ADAMS), with
  its model in :mod:`~prs3opt.oracles.mjcf`, its rotations in :mod:`~prs3opt.oracles.rotations`
  and its results in :mod:`~prs3opt.oracles.results`;
- :mod:`~prs3opt.oracles.topp`: a time-optimal path parameterisation by reachability analysis
  (NumPy only), against which ``time_optimal`` plans are checked.

Nothing is imported here, so that the TOPP does not load MuJoCo: import the modules.
"""
