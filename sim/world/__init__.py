"""The world a mission flies over: fields (read, downloaded or generated), the textured PyBullet
ground and the renderers that photograph it. Imports sim.core only."""
