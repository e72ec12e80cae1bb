# The paper's Simulation 1 over 100 noise seeds, offline: the spread of every figure.
scenario: ../circle.yaml
runner: simulate
vary:
  noise.seed: {range: [1, 101]}
