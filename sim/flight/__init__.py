"""The flight: the rotor-force quadrotor, its controller, Ruckig trajectories between waypoints,
the physics loop on the simulation clock and its telemetry. Imports sim.core only."""
