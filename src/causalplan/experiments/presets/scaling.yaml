name: scaling
description: |
  Does asking the LLM several times per step help? llm and llm+hcm draw k = 1, 2, 4 or 8 answers per
  step from the embedded model and pick one by each rule (the first, a vote, the belief, the LLM's
  probabilities), on the four lamps, both tasks. The report draws reward and LLM tokens per step against k.
objects: [wall_lamp, desk_lamp, flashlight, kerosene_lamp]
tasks: [assembly, troubleshooting]
planners:
  - name: llm
    label: llm k=1
    options: {llm: smollm2, temperature: 0.7, samples: 1, selection: first}
  - name: llm
    label: llm k=1 hcm
    options: {llm: smollm2, temperature: 0.7, samples: 1, selection: hcm}
  - name: llm
    label: llm k=2 first
    options: {llm: smollm2, temperature: 0.7, samples: 2, selection: first}
  - name: llm
    label: llm k=2 vote
    options: {llm: smollm2, temperature: 0.7, samples: 2, selection: vote}
  - name: llm
    label: llm k=2 hcm
    options: {llm: smollm2, temperature: 0.7, samples: 2, selection: hcm}
  - name: llm
    label: llm k=2 logprob
    options: {llm: smollm2, temperature: 0.7, samples: 2, selection: logprob}
  - name: llm
    label: llm k=4 first
    options: {llm: smollm2, temperature: 0.7, samples: 4, selection: first}
  - name: llm
    label: llm k=4 vote
    options: {llm: smollm2, temperature: 0.7, samples: 4, selection: vote}
  - name: llm
    label: llm k=4 hcm
    options: {llm: smollm2, temperature: 0.7, samples: 4, selection: hcm}
  - name: llm
    label: llm k=4 logprob
    options: {llm: smollm2, temperature: 0.7, samples: 4, selection: logprob}
  - name: llm
    label: llm k=8 first
    options: {llm: smollm2, temperature: 0.7, samples: 8, selection: first}
  - name: llm
    label: llm k=8 vote
    options: {llm: smollm2, temperature: 0.7, samples: 8, selection: vote}
  - name: llm
    label: llm k=8 hcm
    options: {llm: smollm2, temperature: 0.7, samples: 8, selection: hcm}
  - name: llm
    label: llm k=8 logprob
    options: {llm: smollm2, temperature: 0.7, samples: 8, selection: logprob}
  - name: llm+hcm
    label: llm+hcm k=1
    options: {llm: smollm2, temperature: 0.7, samples: 1, selection: first}
  - name: llm+hcm
    label: llm+hcm k=1 hcm
    options: {llm: smollm2, temperature: 0.7, samples: 1, selection: hcm}
  - name: llm+hcm
    label: llm+hcm k=2 first
    options: {llm: smollm2, temperature: 0.7, samples: 2, selection: first}
  - name: llm+hcm
    label: llm+hcm k=2 vote
    options: {llm: smollm2, temperature: 0.7, samples: 2, selection: vote}
  - name: llm+hcm
    label: llm+hcm k=2 hcm
    options: {llm: smollm2, temperature: 0.7, samples: 2, selection: hcm}
  - name: llm+hcm
    label: llm+hcm k=2 logprob
    options: {llm: smollm2, temperature: 0.7, samples: 2, selection: logprob}
  - name: llm+hcm
    label: llm+hcm k=4 first
    options: {llm: smollm2, temperature: 0.7, samples: 4, selection: first}
  - name: llm+hcm
    label: llm+hcm k=4 vote
    options: {llm: smollm2, temperature: 0.7, samples: 4, selection: vote}
  - name: llm+hcm
    label: llm+hcm k=4 hcm
    options: {llm: smollm2, temperature: 0.7, samples: 4, selection: hcm}
  - name: llm+hcm
    label: llm+hcm k=4 logprob
    options: {llm: smollm2, temperature: 0.7, samples: 4, selection: logprob}
  - name: llm+hcm
    label: llm+hcm k=8 first
    options: {llm: smollm2, temperature: 0.7, samples: 8, selection: first}
  - name: llm+hcm
    label: llm+hcm k=8 vote
    options: {llm: smollm2, temperature: 0.7, samples: 8, selection: vote}
  - name: llm+hcm
    label: llm+hcm k=8 hcm
    options: {llm: smollm2, temperature: 0.7, samples: 8, selection: hcm}
  - name: llm+hcm
    label: llm+hcm k=8 logprob
    options: {llm: smollm2, temperature: 0.7, samples: 8, selection: logprob}
alpha: 0.9
beta: 0.7
runs: 2
seed: 2025
faults: 2
causal_model: expert
comparisons: [[llm+hcm k=1, llm k=1], [llm+hcm k=8 hcm, llm+hcm k=1], [llm k=8 hcm, llm k=1], [llm k=8 vote, llm k=1]]
