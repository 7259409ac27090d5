"""TorchRL's PPO as its PPO tutorial writes it (``tutorials/sphinx-tutorials/coding_ppo.py``):
its hyperparameters and its loop, on ``GymEnv(env_id)``, less its ``DoubleToFloat``, which
refuses an observation that is float32 already (the tutorial's pendulum observes float64).

The tutorial's settings: three ``Tanh`` layers of 256 cells for the policy (a ``TanhNormal``
across the action box) and the value; ``ObservationNorm`` from 1000 random steps and
``StepCounter``; batches of 1000 frames (fewer when ``steps`` is), 10
epochs of sub-batches of 64 per batch, ``ClipPPOLoss`` with clip 0.2, entropy 1e-4, critic
coefficient 1, smooth-L1 critic; GAE with gamma 0.99, lambda 0.95; Adam at 3e-4 on a cosine
schedule to 0 over the batches, gradients clipped at norm 1. The tutorial's budget is 50k frames;
``steps`` is the budget here. ``GymEnv`` passes ``frameskip`` to ``gym.make`` and drops it on
the ``TypeError`` that an env which does not take it raises
(:class:`parkour_gym.errors.UnknownParameter`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from agents.clients import not_installed

NAME = "torchrl"

#: The tutorial's hyperparameters.
NUM_CELLS, LR, MAX_GRAD_NORM = 256, 3e-4, 1.0
FRAMES_PER_BATCH, SUB_BATCH_SIZE, NUM_EPOCHS = 1000, 64, 10
CLIP_EPSILON, GAMMA, LMBDA, ENTROPY_EPS = 0.2, 0.99, 0.95, 1e-4
#: Random steps the tutorial's ``ObservationNorm.init_stats`` takes.
NORM_STEPS = 1000


def missing() -> str | None:
    return not_installed("torchrl", "tensordict", install="pip install torchrl")


def _network(out: int):
    from torch import nn

    return [nn.LazyLinear(NUM_CELLS), nn.Tanh(), nn.LazyLinear(NUM_CELLS), nn.Tanh(),
            nn.LazyLinear(NUM_CELLS), nn.Tanh(), nn.LazyLinear(out)]


def run(env_id: str, steps: int, seed: int) -> Callable[[np.ndarray], np.ndarray]:
    """The tutorial's PPO trained ``steps`` frames (env steps); the policy's deterministic action
    (the ``TanhNormal``'s mode, :class:`~tensordict.nn.ExplorationType` ``DETERMINISTIC``) on the
    normalized observation."""
    import torch
    from tensordict import TensorDict
    from tensordict.nn import TensorDictModule
    from tensordict.nn.distributions import NormalParamExtractor
    from torch import nn
    from torchrl.collectors import Collector
    from torchrl.data.replay_buffers import ReplayBuffer
    from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
    from torchrl.data.replay_buffers.storages import LazyTensorStorage
    from torchrl.envs import Compose, ObservationNorm, StepCounter, TransformedEnv
    from torchrl.envs.libs.gym import GymEnv
    from torchrl.envs.utils import ExplorationType, set_exploration_type
    from torchrl.modules import ProbabilisticActor, TanhNormal, ValueOperator
    from torchrl.objectives import ClipPPOLoss
    from torchrl.objectives.value import GAE

    import parkour_gym  # noqa: F401  (registers the ids)

    torch.manual_seed(seed)
    frames_per_batch = min(FRAMES_PER_BATCH, steps)
    env = TransformedEnv(GymEnv(env_id), Compose(ObservationNorm(in_keys=["observation"]), StepCounter()))
    env.set_seed(seed)
    env.transform[0].init_stats(num_iter=NORM_STEPS, reduce_dim=0, cat_dim=0)
    actions = env.action_spec
    actor = ProbabilisticActor(
        TensorDictModule(nn.Sequential(*_network(2 * actions.shape[-1]), NormalParamExtractor()),
                         in_keys=["observation"], out_keys=["loc", "scale"]),
        spec=actions, in_keys=["loc", "scale"], distribution_class=TanhNormal,
        distribution_kwargs={"low": actions.space.low, "high": actions.space.high},
        return_log_prob=True)
    critic = ValueOperator(nn.Sequential(*_network(1)), in_keys=["observation"])
    actor(env.reset())  # the lazy layers take their sizes
    critic(env.reset())
    collector = Collector(env, actor, frames_per_batch=frames_per_batch, total_frames=steps,
                          split_trajs=False)
    buffer = ReplayBuffer(storage=LazyTensorStorage(frames_per_batch),
                          sampler=SamplerWithoutReplacement())
    advantage = GAE(gamma=GAMMA, lmbda=LMBDA, value_network=critic, average_gae=True)
    loss = ClipPPOLoss(actor, critic, clip_epsilon=CLIP_EPSILON, entropy_bonus=bool(ENTROPY_EPS),
                       entropy_coeff=ENTROPY_EPS, critic_coeff=1.0, loss_critic_type="smooth_l1")
    optim = torch.optim.Adam(loss.parameters(), LR)
    scheduler = torch.optim.lr_scheduler.CosineAnnealingLR(optim, max(1, steps // frames_per_batch), 0.0)
    for batch in collector:
        for _ in range(NUM_EPOCHS):
            with torch.no_grad():
                advantage(batch)
            buffer.extend(batch.reshape(-1))
            for _ in range(max(1, frames_per_batch // SUB_BATCH_SIZE)):
                values = loss(buffer.sample(SUB_BATCH_SIZE))
                total = values["loss_objective"] + values["loss_critic"] + values["loss_entropy"]
                total.backward()
                torch.nn.utils.clip_grad_norm_(loss.parameters(), MAX_GRAD_NORM)
                optim.step()
                optim.zero_grad()
        scheduler.step()
    collector.shutdown()
    normalize = env.transform[0]

    def policy(obs: np.ndarray) -> np.ndarray:
        data = TensorDict({"observation": torch.as_tensor(np.asarray(obs, np.float32))[None]}, [1])
        with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
            return actor(normalize(data))["action"][0].numpy()

    return policy
