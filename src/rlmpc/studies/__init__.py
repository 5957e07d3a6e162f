"""Running the controllers: scenario files (their schema, reading and building), the paper's
experiment, closed-loop simulation, Monte Carlo campaigns (what they compute, the rows of a
run, where chunks run, the files of their folder and their summary) and their store,
reports and figures."""
