# Toilet. Part functions are ours (the paper publishes only the wall lamp's).
name: toilet
display_name: toilet
function: Flush waste away with water from the tank
parts:
  Tank: {function: Store water for the flush, aliases: [tank]}
  Supply_line: {function: Carry water from the mains to the tank, aliases: [supply]}
  Float: {function: Stop the inflow when the tank is full, aliases: [float]}
  Handle: {function: Start the flush when pressed, aliases: [handle]}
  Chain: {function: Lift the flapper when the handle is pressed, aliases: [chain]}
  Flapper: {function: Release water from the tank into the bowl, aliases: [flapper]}
  Refill_tube: {function: Refill the bowl after a flush, aliases: [refill]}
  Bowl: {function: Hold water and waste and send them to the drain, aliases: [bowl]}
  Seat: {function: Give a place to sit, aliases: [seat]}
  Closet_flange: {function: Connect the bowl to the drain pipe, aliases: [closet]}
assembly:
  connections: [[Tank, Supply_line], [Supply_line, Float], [Tank, Handle], [Handle, Chain], [Chain, Flapper], [Refill_tube, Flapper], [Flapper, Bowl], [Bowl, Seat], [Bowl, Closet_flange], [Refill_tube, Bowl], [Flapper, Tank]]
  causal_model: [[Bowl, Refill_tube], [Chain, Flapper], [Flapper, Refill_tube], [Chain, Tank], [Float, Tank], [Bowl, Closet_flange], [Supply_line, Tank], [Bowl, Tank], [Closet_flange, Seat], [Chain, Handle], [Bowl, Seat]]
troubleshooting:
  problem: The toilet does not flush
  faults: [[Tank, Handle], [Supply_line, Tank], [Tank, Flapper], [Handle, Chain], [Flapper, Chain], Tank, Handle, Supply_line, Chain, Flapper, [Float, Supply_line], Float]
  causal_model: [[Tank, Handle], [Supply_line, Tank], [Tank, Flapper], [Handle, Chain], [Flapper, Chain], Tank, Handle, Supply_line, Chain, Flapper, [Float, Supply_line], Float]
