"""The environments' benchmarks, apart from the environments they measure.

* :mod:`parkour_gym.bench.env`: ``parkour-bench-env``, the environments' step time and vector
  throughput next to Gymnasium's CartPole, the recommended ``-v2`` beside ``-v1`` (``--v2``),
  and the twins' vector envs (``--twins``);
* :mod:`parkour_gym.bench.startup`: ``parkour-bench-startup`` (and ``parkour-bench-env
  --startup``), where a fresh process's time goes before its first step;
* :mod:`parkour_gym.bench.jax_env`: its ``--jax``, the JAX twins beside gymnax's Pendulum-v1
  and their compile times.
"""


def verdict(met: bool) -> str:
    """How every benchmark prints an aim: ``MET`` or ``NOT MET``."""
    return "MET" if met else "NOT MET"
