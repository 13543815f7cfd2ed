"""Making and judging the network's weights: render datasets with the simulator's camera, train,
calibrate and evaluate. Unlike the runtime modules of perception/, these may use sim.world."""
