"""imanet-sumo: multi-agent attentional communication on grid tasks and SUMO junctions.

Public entry points:

- :data:`ENV_IDS`, :func:`make_env` (PettingZoo ``ParallelEnv``) and
  :func:`make_batch_env` (B envs stepped together, see :mod:`gridworld.core`).
"""

from imanet_sumo.registry import ENV_IDS, env_spec, make_batch_env, make_env

__all__ = ["ENV_IDS", "env_spec", "make_env", "make_batch_env"]
__version__ = "0.1.0"
