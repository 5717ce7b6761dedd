# Kerosene lamp. Part functions are ours (the paper publishes only the wall lamp's).
name: kerosene_lamp
display_name: kerosene lamp
function: Provide light by burning kerosene
parts:
  Kerosene_tank: {function: Hold the kerosene fuel, aliases: [kerosenetank]}
  Burner: {function: Hold the wick and control the flame height, aliases: [burner]}
  Chimney: {function: Shield the flame and draw air for clean burning, aliases: [chimney]}
  Wick: {function: Draw fuel up to the flame, aliases: [wick]}
  Lighter: {function: Ignite the wick, aliases: [lighter]}
assembly:
  connections: [[Kerosene_tank, Burner], [Burner, Wick], [Lighter, Wick], [Chimney, Burner]]
  causal_model: [[Kerosene_tank, Burner], [Kerosene_tank, Lighter], [Burner, Wick], [Lighter, Wick], [Wick, Chimney]]
troubleshooting:
  problem: No flame is being produced
  faults: [[Kerosene_tank, Burner], [Burner, Wick], [Lighter, Wick], [Kerosene_tank, Lighter], Kerosene_tank, Burner, Lighter, Wick]
  causal_model: [[Kerosene_tank, Burner], [Burner, Wick], [Lighter, Wick], [Kerosene_tank, Lighter], Kerosene_tank, Burner, Lighter, Wick]
