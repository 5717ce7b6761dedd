name: sensitivity
description: |
  alpha x beta sensitivity of the HCM planners on the four lamps (the paper's open question, §5).
  alpha in {0.5, 0.6, 0.7, 0.8, 0.9, 0.99} for greedy, pomcp+hcm and llm+hcm, times beta in {0.1, 0.3, 0.5, 0.7, 0.9, logprobs}
  for llm+hcm (embedded SmolLM2; llm is its baseline), on the four lamps, both tasks, every fault, 1 run, expert model.
objects: [wall_lamp, desk_lamp, flashlight, kerosene_lamp]
tasks: [assembly, troubleshooting]
planners:
  - name: greedy
  - name: pomcp+hcm
  - name: llm
    options: {llm: smollm2}
  - name: llm+hcm
    options: {llm: smollm2}
alpha: [0.5, 0.6, 0.7, 0.8, 0.9, 0.99]
beta: [0.1, 0.3, 0.5, 0.7, 0.9, logprobs]
simulations: 1024
runs: 1
seed: 2025
faults: all
causal_model: expert
comparisons: [[llm+hcm, llm]]
