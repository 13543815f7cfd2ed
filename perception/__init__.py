"""Perception: ERFNet, inference, metrics, the fused field map; training in perception.training."""
from sim.core.threads import prefer_passive_openmp

prefer_passive_openmp()
