"""RL clients as they come: each library's own PPO, with its own defaults, on a registered id.

``python -m agents.clients`` (:mod:`agents.clients.__main__`) trains every installed client on
``ParkourBot-Climb-v2`` and ``ParkourBot-Bounce-v2`` and prints each policy's ``J`` beside the
planner's and a uniform random policy's. The ``-v2`` ids are made for this: actions in
``[-1, 1]`` across the feasible set of the coming impact, rewards of order one, so a client
needs no wrapper, no hyperparameter file and no glue beyond ``import parkour_gym``.

The interface of a client module ``agents.clients.<name>``:

* ``NAME``: the client's name, as in :data:`CLIENTS`;
* ``missing() -> str | None``: why it cannot run here, one line with the install command
  (``"sbx is not installed: pip install sbx-rl"``), or ``None``;
* ``run(env_id, steps, seed) -> policy``: trains the client's own default PPO (its
  documented defaults, nothing tuned) for about ``steps`` environment steps (impacts) on
  ``gym.make(env_id)``, seeded with ``seed``, and returns its deterministic policy: a callable
  from one observation (``np.ndarray`` of the env's observation space) to one action
  (``np.ndarray`` in its action space).

A client that cannot be used as a library is listed in :data:`CLIENTS` with the reason.
"""

from __future__ import annotations

import importlib
import importlib.util
from types import ModuleType

#: Client name -> ``None`` (its module ``agents.clients.<name>`` says whether it runs) or the
#: reason it cannot run as a library.
CLIENTS: dict[str, str | None] = {
    "sb3": None,
    "zoo": None,
    "sbx": None,
    "torchrl": None,
    "skrl": None,
    "cleanrl": (
        "CleanRL is single-file scripts, not a library: ppo_continuous_action.py trains under "
        "`if __name__ == '__main__'` and returns nothing, and its PyPI release (1.2.0) needs "
        "Python < 3.11, gym 0.23.1 and stable-baselines3 1.2.0; run the script itself "
        "(docs/agents.md)"
    ),
    "rejax_ppo": None,
    "purejaxrl": (
        "PureJaxRL is single-file scripts, not a library: its PPO loop is written against an env "
        "of gymnax's API, which parkour_gym.jax.make(id, api='gymnax-0.0') is (the five values "
        "its loop unpacks; tests/test_jax_gymnax.py runs such a loop); run the script on it "
        "(docs/jax.md)"
    ),
}


def check_clients(names: list[str]) -> list[str]:
    """``names`` checked against :data:`CLIENTS`; ``ValueError`` naming the first unknown one."""
    for name in names:
        if name not in CLIENTS:
            raise ValueError(f"unknown client {name!r}; choose from {', '.join(CLIENTS)}")
    return list(names)


def load(name: str) -> ModuleType | None:
    """The module of client ``name``, or ``None`` where it has none (not in this checkout, or
    not runnable as a library)."""
    check_clients([name])
    if CLIENTS[name] is not None or importlib.util.find_spec(f"{__name__}.{name}") is None:
        return None
    return importlib.import_module(f"{__name__}.{name}")


def missing(name: str) -> str | None:
    """Why client ``name`` cannot run here (one line), or ``None`` if it can."""
    check_clients([name])
    if CLIENTS[name] is not None:
        return CLIENTS[name]
    module = load(name)
    if module is None:
        return f"agents/clients/{name}.py is not in this checkout"
    return module.missing()


def not_installed(*modules: str, install: str) -> str | None:
    """A client module's :func:`missing`: the first of ``modules`` that cannot be imported, as
    ``"<module> is not installed: <install>"``, else ``None``."""
    for module in modules:
        if importlib.util.find_spec(module) is None:
            return f"{module} is not installed: {install}"
    return None
