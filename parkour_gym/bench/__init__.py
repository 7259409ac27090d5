"""The environments' benchmarks, apart from the environments they measure.

* :mod:`parkour_gym.bench.env`: ``parkour-bench-env``, the environments' step time and vector
  throughput next to Gymnasium's CartPole, their start-up, and the twins' vector envs
  (``--twins``).
"""
