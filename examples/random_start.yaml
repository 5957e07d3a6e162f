# yaml-language-server: $schema=./scenario.schema.json
# The paper's scenario with e(0) drawn per run from a box, and a grid over the Laguerre pole.
run:
  plant: linear
campaign:
  seed: 1
  initial_error_low: [-0.2, -0.2, -0.3]
  initial_error_high: [0.2, 0.2, 0.3]
  grid:
    pole: [0.7, 0.8, 0.9]
