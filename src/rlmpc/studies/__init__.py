"""Running the controllers: scenario files (their schema, reading and building), the paper's
experiment, closed-loop simulation, Monte Carlo campaigns and their store, reports and figures."""
