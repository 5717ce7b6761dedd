name: crowd
description: |
  Every crowd participant's causal model of the four lamps (from Basu et al. 2025), played by pomcp+hcm,
  greedy and llm+hcm (the embedded SmolLM2 model) on both tasks, beside the expert's and ChatGPT's models
  and, for troubleshooting, the aggregate and ensemble models; 1 run per fault location and model, POMCP
  at 1,024 simulations per step. Long (thousands of episodes): try it with --limit first; the report
  shows the spread of the participants' models.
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
