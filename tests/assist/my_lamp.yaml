# My reading lamp: four parts, how they connect, what can go wrong.
name: my_lamp
display_name: my lamp
function: Light the desk
parts:
  Plug: {function: Take electricity from the wall}
  Cord: {function: Carry electricity to the switch}
  Switch: {function: Turn the light on and off}
  Bulb: {function: Make light}
assembly:
  connections: [[Plug, Cord], [Cord, Switch], [Switch, Bulb]]   # how it goes together
  causal_model: [[Plug, Cord], [Cord, Switch], [Switch, Bulb]]  # what you believe connects
troubleshooting:
  problem: The lamp does not light
  faults: [Bulb, Switch, Cord, Plug, [Switch, Bulb]]            # what could be broken
  causal_model: [Bulb, Switch, [Switch, Bulb]]                  # what you suspect first
