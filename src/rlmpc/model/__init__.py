"""The robot and what it tracks: geometry and slip, references (the circle and sampled
trajectories: the sampled :class:`~rlmpc.model.trajectory.Trajectory`, the path builders of
:mod:`~rlmpc.model.paths`, the speed profile of :mod:`~rlmpc.model.profile` and the path
files of :mod:`~rlmpc.model.path_files`), the tracking-error model (paper Eqs. 4-8), the
problem (weights, E, U, D), the plants the controllers are run on, and the online slip
estimator."""
