"""Running the controllers: scenario files, the paper's experiment, closed-loop simulation,
Monte Carlo campaigns and their store, reports and figures."""
