name: quick
description: |
  The paper's grid cut down to about a minute on 2 cores with the embedded model (benchmarks/quick_grid.py
  prints the time): wall lamp and flashlight, both tasks, the first 2 fault locations, 1 run, POMCP at 1,024 simulations per step.
objects: [wall_lamp, flashlight]
tasks: [assembly, troubleshooting]
planners:
  - name: pomcp
  - name: pomcp+hcm
  - name: llm
    options: {llm: smollm2}
  - name: llm+hcm
    options: {llm: smollm2}
alpha: 0.9
beta: 0.7
simulations: 1024
runs: 1
seed: 2025
faults: 2
causal_model: expert
comparisons: [[llm+hcm, llm], [pomcp+hcm, pomcp]]
