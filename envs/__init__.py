"""JAX environments: the Unity ML-Agents v0.4 Tennis task (Udacity build).

Importing it registers nothing: ``envs.adapters.gymnasium`` registers ``jaxddpg/Tennis-v0``
with Gymnasium when it is imported."""
from envs.tennis import Tennis, TennisPhysics
from envs.wrappers import AutoReset, make_vec_env

__all__ = ["AutoReset", "Tennis", "TennisPhysics", "make_vec_env"]
