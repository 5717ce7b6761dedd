# Desk lamp. Part functions are ours (the paper publishes only the wall lamp's).
name: desk_lamp
display_name: desk lamp
function: Provide adjustable light on a desk
parts:
  Cord: {function: Carry electricity from the outlet to the lamp, aliases: [cord]}
  Outlet: {function: Supply electricity from the mains, aliases: [outlet]}
  Base: {function: Hold the lamp upright and stable, aliases: [base]}
  Lightbulb: {function: Generate light, aliases: [lightbulb]}
  Pull_chain: {function: Switch the light on and off, aliases: [pullchain]}
  Shade: {function: Direct the light and reduce glare, aliases: [shade]}
assembly:
  connections: [[Outlet, Cord], [Cord, Lightbulb], [Base, Lightbulb], [Pull_chain, Lightbulb], [Shade, Lightbulb]]
  causal_model: [[Shade, Base], [Lightbulb, Shade], [Pull_chain, Lightbulb], [Outlet, Cord], [Cord, Lightbulb]]
troubleshooting:
  problem: No light is being produced
  faults: [[Outlet, Cord], [Cord, Lightbulb], [Pull_chain, Lightbulb], Lightbulb, Pull_chain, Outlet, Cord]
  causal_model: [Outlet, Cord, Lightbulb, Pull_chain, [Pull_chain, Lightbulb], [Outlet, Cord], [Cord, Lightbulb]]
