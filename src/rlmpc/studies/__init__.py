"""Running the controllers: scenarios (the value, its file's schema, reading and writing the
files, and what a scenario builds), the paper's experiment, closed-loop simulation, Monte Carlo
campaigns (what they compute, the rows of a run, where chunks run, the files of their folder
and their summary) and their store, reports and figures."""
