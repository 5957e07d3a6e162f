"""The robot and what it tracks: geometry and slip, references (the circle and sampled
trajectories), the tracking-error model (paper Eqs. 4-8), the problem (weights, E, U, D),
the plants the controllers are run on, and the online slip estimator."""
