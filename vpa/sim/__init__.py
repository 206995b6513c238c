"""Simulated domains (pybullet, headless, 64×64 images): two-block, block-wall, rope.

Build one with :func:`make_env`; every domain implements :class:`Env`.
"""

from vpa.sim.base import Env, EnvSpec
from vpa.sim.registry import ENV_NAMES, make_env

__all__ = ["ENV_NAMES", "Env", "EnvSpec", "make_env"]
