"""Physics-based simulator of adaptive multi-resolution UAV mapping missions."""
from sim.core.threads import prefer_passive_openmp

prefer_passive_openmp()
