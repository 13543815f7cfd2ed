"""Perception: ERFNet, inference, metrics, the fused field map; training in perception.training."""
