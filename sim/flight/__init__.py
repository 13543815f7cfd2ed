"""The flight: the rotor-force quadrotor, its controller, Ruckig trajectories between waypoints,
the physics loop on the simulation clock and its telemetry, and fault injection (wind with Dryden
gusts, noise on the state the controller sees; sim/flight/wind_envelope.py measures the wind bound).
Imports sim.core only."""
