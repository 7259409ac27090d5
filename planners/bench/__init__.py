"""The planners' benchmarks and their peers, apart from the library they measure.

* :mod:`planners.bench.plan`: ``parkour-bench-plan``, every method's iterations, evaluations and
  times, the gradients' costs, the long climbs and the aims;
* :mod:`planners.bench.casadi_peer`: CasADi + IPOPT on the multiple-shooting formulation of the
  same tasks (the peer ``parkour-bench-plan`` times against Gauss-Newton);
* :mod:`planners.bench.crocoddyl_peer`: Crocoddyl's FDDP and box-FDDP on the climb as a shooting
  problem of Python action models on the project's kernels (the structured peer);
* :mod:`planners.bench.jax_peer`: the ParkourBot's cost written by hand in ``jax.numpy`` (the
  JAX gradient peer);
* :mod:`planners.bench.twins`: each guard-only and integrated system against its closed-form
  twin (``parkour-bench-plan --twins``).
"""
