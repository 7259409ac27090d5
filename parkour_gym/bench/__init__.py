"""The environments' benchmarks, apart from the environments they measure.

* :mod:`parkour_gym.bench.env`: ``parkour-bench-env``, the environments' step time and vector
  throughput next to Gymnasium's CartPole, their start-up, and the twins' vector envs
  (``--twins``);
* :mod:`parkour_gym.bench.jax_env`: its ``--jax``, the JAX twins beside gymnax's Pendulum-v1
  and their compile times.
"""


def verdict(met: bool) -> str:
    """How every benchmark prints an aim: ``MET`` or ``NOT MET``."""
    return "MET" if met else "NOT MET"
