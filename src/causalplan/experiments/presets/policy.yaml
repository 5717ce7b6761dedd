name: policy
description: |
  How the LLM's choice of action is turned into a step, on the four lamps, both tasks, embedded model:
  llm and llm+hcm as in the paper, llm that may name only untried actions, llm acting on its most
  probable action, and llm+hcm acting on the product of the belief and the LLM's probabilities.
  `causalplan failures` then shows how often each one repeats itself or names something invalid.
objects: [wall_lamp, desk_lamp, flashlight, kerosene_lamp]
tasks: [assembly, troubleshooting]
planners:
  - name: llm
    options: {llm: smollm2}
  - name: llm
    label: llm mask
    options: {llm: smollm2, mask: tried}
  - name: llm
    label: llm score
    options: {llm: smollm2, policy: score}
  - name: llm+hcm
    options: {llm: smollm2}
  - name: llm+hcm
    label: llm+hcm product
    options: {llm: smollm2, policy: score, selection: product}
alpha: 0.9
beta: 0.7
runs: 2
seed: 2025
faults: 2
causal_model: expert
comparisons: [[llm+hcm product, llm+hcm], [llm score, llm], [llm mask, llm], [llm+hcm, llm]]
