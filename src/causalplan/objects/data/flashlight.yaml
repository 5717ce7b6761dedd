# Flashlight. Part functions are ours (the paper publishes only the wall lamp's).
name: flashlight
display_name: flashlight
function: Provide portable light
parts:
  Batteries: {function: Store and supply electricity, aliases: [batteries]}
  Switch_and_circuit: {function: Close the circuit to turn the light on, aliases: [switchandcircuit]}
  Lens: {function: Focus and protect the light beam, aliases: [lens]}
  Lightbulb: {function: Generate light, aliases: [lightbulb]}
assembly:
  connections: [[Batteries, Switch_and_circuit], [Batteries, Lightbulb], [Switch_and_circuit, Lightbulb], [Lens, Lightbulb]]
  causal_model: [[Switch_and_circuit, Lightbulb], [Batteries, Switch_and_circuit], [Lightbulb, Lens]]
troubleshooting:
  problem: No light is being produced
  faults: [[Batteries, Switch_and_circuit], [Batteries, Lightbulb], [Switch_and_circuit, Lightbulb], Switch_and_circuit, Batteries, Lightbulb]
  causal_model: [[Switch_and_circuit, Lightbulb], [Batteries, Switch_and_circuit], Lightbulb, Switch_and_circuit, Batteries]
