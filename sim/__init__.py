"""Simulation side of the mission: field, PyBullet world, camera, vehicle, flight, conductor."""
