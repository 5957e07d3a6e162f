"""Robots beyond the kinematic model: the MuJoCo robot (extra ``rlmpc[mujoco]``)."""
