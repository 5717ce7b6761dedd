# Sink. Part functions are ours (the paper publishes only the wall lamp's).
# The expert assembly model is "sink 1" of Basu et al. (2025); "sink 2" is attached as a further model.
name: sink
display_name: sink
function: Supply water for washing and drain it away
parts:
  Shutoff_valve: {function: Stop or allow the water supply to the sink, aliases: [shutoff]}
  Water_supply: {function: Carry pressurised water to the faucet, aliases: [watersupply]}
  Faucet: {function: Deliver water into the basin, aliases: [faucet]}
  Taps: {function: Open and close the flow of water, aliases: [taps]}
  Sink_trap: {function: Hold water to block sewer gases, aliases: [sinktrap]}
  Tailpiece: {function: Carry water from the drain to the trap, aliases: [tailpiece]}
  Drain: {function: Let water leave the basin, aliases: [drain]}
  Basin: {function: Hold water for use, aliases: [basin]}
assembly:
  connections: [[Shutoff_valve, Water_supply], [Water_supply, Faucet], [Taps, Faucet], [Sink_trap, Tailpiece], [Tailpiece, Drain], [Drain, Basin]]
  causal_model: [[Shutoff_valve, Water_supply], [Faucet, Taps], [Basin, Faucet], [Sink_trap, Tailpiece], [Basin, Drain], [Drain, Tailpiece], [Taps, Water_supply]]
  causal_models:
    sink_2: [[Shutoff_valve, Water_supply], [Faucet, Taps], [Basin, Faucet], [Sink_trap, Tailpiece], [Basin, Drain], [Drain, Tailpiece], [Faucet, Water_supply]]
troubleshooting:
  problem: No water is coming from the faucet
  faults: [[Taps, Faucet], [Water_supply, Faucet], [Shutoff_valve, Water_supply], Taps, Faucet, Water_supply, Shutoff_valve]
  causal_model: [[Taps, Faucet], [Water_supply, Faucet], [Shutoff_valve, Water_supply], Taps, Faucet, Water_supply, Shutoff_valve]
