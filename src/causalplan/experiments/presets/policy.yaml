name: policy
description: |
  Issue 11 §3, the LLM's whole action distribution against the paper's rule, on the four lamps, both tasks,
  embedded model: llm as in the paper, llm with mask tried (the answer can name only untried actions),
  llm acting on argmax p_LLM (policy score), llm+hcm as in the paper, and llm+hcm acting on
  argmax B · p_LLM^τ (policy score, selection product). `causalplan failures` shows the repeat/invalid rates.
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
