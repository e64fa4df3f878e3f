"""Tennis through other libraries' interfaces, one module each (each needs its library, an
optional extra of jaxddpg; a missing one fails with a one-line message naming it):

- ``envs.adapters.brax.TennisJoint``: a Brax ``Env`` for single-agent trainers (obs 48, action
  4, the reward summed over the rackets), e.g. ``brax.training.agents.ppo.train``;
- ``envs.adapters.gymnasium.TennisJoint`` and ``TennisVector``: the same joint view as a
  Gymnasium ``Env`` (registered as ``jaxddpg/Tennis-v0``) and ``VectorEnv`` (extra ``gymnasium``);
- ``envs.adapters.pettingzoo.parallel_env``: a PettingZoo ``ParallelEnv`` with agents
  ``player_0`` and ``player_1`` (extra ``pettingzoo``);
- ``envs.adapters.jaxmarl.Tennis``: a JaxMARL ``MultiAgentEnv``, jittable and vmappable (extra
  ``jaxmarl``).

Agent ``player_0`` is racket A (row 0 of ``envs.Tennis``), ``player_1`` racket B.
"""
from __future__ import annotations

import importlib

AGENTS = ("player_0", "player_1")


def require(module: str, extra: str):
    """``import module``, or an ImportError whose one line names the extra to install."""
    try:
        return importlib.import_module(module)
    except ImportError:
        raise ImportError(f"this adapter needs {module.split('.')[0]}: pip install 'jaxddpg[{extra}]'") from None
