name: paper
description: |
  The full grid of the paper's §4 (Figures 4-7): 7 objects, both tasks, pomcp, pomcp+hcm, llm and
  llm+hcm, 10 runs of every fault location. The LLM planners use the embedded SmolLM2-135M model; point
  `llm` at an OpenAI-compatible model (e.g. gpt-4o, with beta from logprobs) to reproduce the paper's numbers.
objects: [wall_lamp, desk_lamp, flashlight, kerosene_lamp, bicycle, sink, toilet]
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
simulations: 16384
runs: 10
seed: 2025
faults: all
causal_model: expert
comparisons: [[llm+hcm, llm], [pomcp+hcm, pomcp]]
