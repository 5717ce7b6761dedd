# Wall lamp. Part functions and the whole-object function are the paper's own (Fig. 8).
# Part order follows the prompt of Fig. 8.
name: wall_lamp
display_name: wall lamp
function: Provide elevated and directed light
parts:
  Backplate: {function: Support elevation and stability, aliases: [backplate]}
  Lamp_body: {function: Adjust light direction, aliases: [lampbody]}
  Lightbulb: {function: Generate light, aliases: [lightbulb]}
  Cord: {function: Supply electricity, aliases: [cord]}
assembly:
  connections: [[Backplate, Lamp_body], [Lamp_body, Lightbulb], [Cord, Lightbulb]]
  causal_model: [[Backplate, Lamp_body], [Lightbulb, Lamp_body], [Cord, Lightbulb]]
troubleshooting:
  problem: No light is being produced
  faults: [Lightbulb, [Cord, Lightbulb], Cord]
  causal_model: [Cord, Lightbulb, [Cord, Lightbulb]]
