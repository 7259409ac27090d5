"""The stable path of the agents' wrappers for RL Baselines3 Zoo files.

The hyperparameter files (``agents/hyperparams/<algo>.yml``, and users' own files in RL Zoo's
format) name the wrappers under ``env_wrapper`` by this dotted path, and RL Zoo imports them by
it::

    env_wrapper:
      - agents.runs.AgentActions: {action_mode: toward_wall}
      - agents.runs.ScaleReward: {scale: 0.1}

So ``agents.runs.AgentActions``, ``agents.runs.ScaleReward`` (and
``agents.runs.ActionModeWrapper``) stay here for good. Their real home is
:mod:`agents.common.wrappers`; the environment they wrap is :mod:`agents.common.envs`, the
run folders :mod:`agents.common.run_folder` and :mod:`agents.common.models`.
"""

from agents.common.wrappers import ActionModeWrapper, AgentActions, ScaleReward

__all__ = ["ActionModeWrapper", "AgentActions", "ScaleReward"]
