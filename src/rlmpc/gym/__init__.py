"""Gymnasium interface (the ``gym`` extra): a scenario's tracking run as an environment.

:class:`SlipRobotEnv` (:mod:`rlmpc.gym.env`) is registered as ``"rlmpc/SlipRobot-v0"`` when
this package is imported; :class:`ControllerPolicy` (:mod:`rlmpc.gym.policy`) runs any rlmpc
controller in it, so a learned policy and robust LMPC are scored by the same return::

    import gymnasium
    import rlmpc.gym

    env = gymnasium.make("rlmpc/SlipRobot-v0", scenario="examples/figure_eight.toml")
    observation, info = env.reset(seed=0)
    observation, reward, terminated, truncated, info = env.step(env.action_space.sample())

``import rlmpc`` does not import Gymnasium; this package needs it. Errors are rlmpc's
(:class:`~rlmpc.errors.ControllerStateError`, :class:`~rlmpc.errors.ParameterError`), bare
and through ``gymnasium.make``: see "Errors" in :mod:`rlmpc.gym.env`.
"""

from __future__ import annotations

from ..errors import DependencyError

try:
    import gymnasium
except ImportError:
    raise DependencyError(
        'rlmpc.gym needs the optional package gymnasium; install it with: '
        'pip install "rlmpc[gym]"'
    ) from None

from .env import ACTION_TOLERANCE, ENV_ID, SlipRobotEnv
from .policy import ControllerPolicy, Evaluation, evaluate

__all__ = ["ACTION_TOLERANCE", "ENV_ID", "ControllerPolicy", "Evaluation", "SlipRobotEnv",
           "evaluate"]

# Without Gymnasium's OrderEnforcing and PassiveEnvChecker wrappers (rlmpc.gym.env, "Errors"):
# the environment enforces the order itself and raises rlmpc's errors, the same bare and
# through gymnasium.make; it passes Gymnasium's full check_env (tests/test_gym.py).
if ENV_ID not in gymnasium.registry:  # a second import (or a reload) registers nothing
    gymnasium.register(id=ENV_ID, entry_point="rlmpc.gym.env:SlipRobotEnv",
                       order_enforce=False, disable_env_checker=True)
