"""Perception: ERFNet, inference, metrics, the fused field map, training."""
