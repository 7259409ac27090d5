"""skrl's PPO with its defaults (``PPO_CFG()``: 16 rollouts, 8 epochs of 2 mini-batches,
learning rate 1e-3, ...) on ``wrap_env(gym.make(env_id))`` and ``SequentialTrainer``.

skrl has no default networks: the policy (Gaussian) and the value (deterministic) come from
skrl's model instantiators, each two hidden layers of 64 ELU units, the size its examples use;
the rest is skrl's defaults, less its TensorBoard logs and checkpoints.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable

import numpy as np

from agents.clients import not_installed

NAME = "skrl"

#: The hidden layers of the policy and the value (skrl's model instantiators need one).
NETWORK = [{"name": "net", "input": "OBSERVATIONS", "layers": [64, 64], "activations": "elu"}]


def missing() -> str | None:
    return not_installed("skrl", "tensorboard", install="pip install skrl")


def run(env_id: str, steps: int, seed: int) -> Callable[[np.ndarray], np.ndarray]:
    """skrl's default PPO trained ``steps`` steps; the policy's mean action (not clipped to the
    action box: skrl's ``clip_actions`` is off by default)."""
    import gymnasium as gym
    import torch
    from skrl.agents.torch.ppo import PPO, PPO_CFG
    from skrl.envs.wrappers.torch import wrap_env
    from skrl.memories.torch import RandomMemory
    from skrl.trainers.torch import SequentialTrainer
    from skrl.utils import set_seed
    from skrl.utils.model_instantiators.torch import deterministic_model, gaussian_model

    import parkour_gym  # noqa: F401  (registers the ids)

    set_seed(seed)
    env = wrap_env(gym.make(env_id), wrapper="gymnasium")
    spaces = {"observation_space": env.observation_space, "action_space": env.action_space,
              "device": env.device}
    models = {"policy": gaussian_model(**spaces, network=NETWORK, output="ACTIONS"),
              "value": deterministic_model(**spaces, network=NETWORK, output="ONE")}
    with tempfile.TemporaryDirectory() as folder:
        cfg = PPO_CFG()
        cfg.experiment.directory = folder
        # no TensorBoard logs or checkpoints (they change no update; the writer's thread would
        # still be writing when the folder goes)
        cfg.experiment.write_interval = cfg.experiment.checkpoint_interval = 0
        agent = PPO(models=models, memory=RandomMemory(memory_size=cfg.rollouts, device=env.device),
                    cfg=cfg, **spaces)
        SequentialTrainer(cfg={"timesteps": steps, "headless": True, "disable_progressbar": True,
                               "close_environment_at_exit": False}, env=env, agents=agent).train()
    env.close()
    policy = agent.models["policy"]

    def act(obs: np.ndarray) -> np.ndarray:
        observations = torch.as_tensor(np.asarray(obs, np.float32), device=env.device)[None]
        with torch.no_grad():
            _, outputs = policy.act({"observations": observations, "states": None}, role="policy")
        return outputs["mean_actions"][0].cpu().numpy()

    return act
