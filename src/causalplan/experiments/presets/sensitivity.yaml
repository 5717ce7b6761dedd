name: sensitivity
description: |
  How much the results depend on alpha (the confidence in the causal model) and beta (the weight of
  the LLM's answer): alpha from 0.5 to 0.99 for greedy, pomcp+hcm and llm+hcm, and beta from 0.1 to 0.9
  or from the LLM's probabilities for llm+hcm (llm is its baseline), on the four lamps, both tasks, every
  fault location, 1 run, the expert causal model.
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
