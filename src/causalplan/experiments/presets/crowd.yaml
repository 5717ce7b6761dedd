name: crowd
description: |
  Every crowd participant's causal model of the four lamps (Basu et al. 2025) with pomcp+hcm, greedy, llm+hcm.
  pomcp+hcm, greedy and llm+hcm (embedded SmolLM2) with every participant's causal model of the four lamps, both tasks, beside the expert, ChatGPT and (troubleshooting)
  aggregate and ensemble models; 1 run per fault location and model, POMCP at 1,024 simulations per step.
  Long (thousands of episodes): try it with --limit, and see benchmarks/crowd_basu2025.py for their numbers.
objects: [wall_lamp, desk_lamp, flashlight, kerosene_lamp]
tasks: [assembly, troubleshooting]
planners:
  - name: pomcp+hcm
  - name: greedy
  - name: llm+hcm
    options: {llm: smollm2}
alpha: 0.9
beta: 0.7
simulations: 1024
runs: 1
seed: 2025
faults: all
causal_model:
  assembly: [expert, crowd, chatgpt]
  troubleshooting: [expert, crowd, aggregate, ensemble, chatgpt]
