"""A system of your own: a ball bounced by a floor that adds energy (README, "Add your own system").

Everything below is the whole definition; the planners, the exact derivatives and the Gymnasium
environments then work on it unchanged.
"""

import numpy as np

from parkour_gym.symbolic import Equations, ImpactInput, Parameter, SymbolicSystem, SystemSpec
from parkour_gym.tasks import TaskEntry, build_task, register_task


def equations(s):  # s holds the sympy symbols: s.z, s.w, s.E, s.g, s.t (flight time), s.T
    import sympy as sp

    w_plus = sp.sqrt(s.w**2 + 2 * s.E)  # the floor reverses the ball and adds energy E (unit mass)
    return Equations(
        flight=[s.z + s.w * s.t - s.g * s.t**2 / 2, s.w - s.g * s.t],   # x(t) from take-off
        duration=(s.w + sp.sqrt(s.w**2 + 2 * s.g * s.z)) / s.g,        # time to reach z = 0
        impact_map=[s.z, w_plus],
        flight_conditions=[("never_lands", s.T > 0, "the ball does not come down to the floor")],
        impact_conditions=[("energy_too_low", s.w**2 + 2 * s.E >= 0, "E removes more than w^2 / 2")],
    )


BALL = SystemSpec(
    name="bouncing-ball", state=("z", "w"),                            # height (m), velocity (m/s)
    inputs=(ImpactInput("E", "energy added per unit mass, J/kg", bounds=(-5.0, 5.0)),),
    parameters=(Parameter("g", 9.81, "gravity, m/s^2", "positive"),),
    equations=equations, controls=("E",),
)


def make_apex_task(name, *, n_impacts=4, apex=(1.0, 1.5, 2.0, 1.5), **params):
    """Bounce to the apex heights ``apex``: target post-impact speed ``sqrt(2 g apex_k)``."""
    system = SymbolicSystem(BALL, **params)
    targets = np.zeros((n_impacts, 2))
    targets[:, 1] = np.sqrt(2 * system.params.g * np.resize(apex, n_impacts))
    weights = np.repeat(np.diag([0.0, 1.0])[None], n_impacts, axis=0)
    return build_task(name, system, np.array([1.0, 0.0]), weights, targets,
                      np.zeros((n_impacts, 1)), options={"n_impacts": n_impacts})


register_task(TaskEntry("ball-apex", make_apex_task, "BouncingBall-Apex-v0",
                        "parkour_gym.envs.impact:ImpactEnv", "parkour_gym.envs.impact:ImpactVectorEnv",
                        BALL))

if __name__ == "__main__":
    import gymnasium as gym

    from parkour_gym.tasks import make_task
    from planners import plan
    from planners.checks import check_gradient

    task = make_task("ball-apex")
    print("gradient check (largest absolute error):", check_gradient(task, task.initial_guess))
    result = plan(task, method="newton")                              # exact Hessian, generated
    print("energies:", result.x[:, 0].round(4), "cost:", result.cost)

    env = gym.make("BouncingBall-Apex-v0")                             # register_task registered it
    obs, info = env.reset(seed=0)
    total = sum(env.step(action)[1] for action in result.x)             # replay the plan
    print("return:", total, "= -J:", -result.cost)
