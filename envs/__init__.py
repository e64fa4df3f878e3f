"""JAX environments: the Unity ML-Agents v0.4 Tennis task (Udacity build)."""
from envs.tennis import Tennis, TennisPhysics
from envs.wrappers import AutoReset, make_vec_env

__all__ = ["AutoReset", "Tennis", "TennisPhysics", "make_vec_env"]
