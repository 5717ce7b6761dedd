# Bicycle. Part names follow the paper (Fig. 9); part functions are ours.
name: bicycle
display_name: bicycle
function: Carry a rider by turning pedalling into forward motion
parts:
  Frame: {function: Hold all other parts together and carry the rider, aliases: [frame]}
  Handlebars: {function: Steer the front wheel, aliases: [handle]}
  Brake_Levers: {function: Work the brakes to slow down, aliases: [brake]}
  Front_Fork: {function: Hold the front wheel and turn with the handlebars, aliases: [fork]}
  Front_Wheel: {function: Roll and steer the bicycle, aliases: [fwheel]}
  Seat: {function: Support the rider, aliases: [seat]}
  Back_Gears: {function: Pass the chain's pull to the back wheel, aliases: [rgears]}
  Front_Gears: {function: Drive the chain from the crank, aliases: [fgears]}
  Pedals: {function: Take the rider's pushing force, aliases: [pedals]}
  Crank_Arm: {function: Turn pedal force into rotation of the front gears, aliases: [crank]}
  Chain: {function: Carry power from the front gears to the back gears, aliases: [chain]}
  Back_Wheel: {function: Drive the bicycle forward, aliases: [bwheel]}
assembly:
  connections: [[Frame, Handlebars], [Handlebars, Brake_Levers], [Frame, Front_Fork], [Front_Fork, Front_Wheel], [Frame, Seat], [Frame, Back_Gears], [Front_Gears, Frame], [Pedals, Crank_Arm], [Crank_Arm, Front_Gears], [Front_Gears, Chain], [Back_Gears, Chain], [Back_Gears, Back_Wheel], [Back_Wheel, Frame]]
  causal_model: [[Back_Wheel, Front_Wheel], [Crank_Arm, Frame], [Front_Fork, Front_Wheel], [Chain, Front_Gears], [Crank_Arm, Front_Gears], [Chain, Back_Gears], [Frame, Handlebars], [Brake_Levers, Handlebars], [Crank_Arm, Pedals], [Back_Wheel, Back_Gears], [Front_Fork, Handlebars], [Frame, Seat]]
troubleshooting:
  problem: Back wheel not spinning
  faults: [[Pedals, Crank_Arm], [Crank_Arm, Front_Gears], [Front_Gears, Chain], [Back_Gears, Chain], [Back_Gears, Back_Wheel], [Frame, Back_Gears], [Back_Wheel, Frame], [Front_Gears, Frame], Pedals, Crank_Arm, Front_Gears, Chain, Back_Gears, Back_Wheel, Frame]
  causal_model: [[Pedals, Crank_Arm], [Crank_Arm, Front_Gears], [Front_Gears, Chain], [Back_Gears, Chain], [Back_Gears, Back_Wheel], [Frame, Back_Gears], [Back_Wheel, Frame], [Front_Gears, Frame], Pedals, Crank_Arm, Front_Gears, Chain, Back_Gears, Back_Wheel, Frame]
