"""Physics-based simulator of adaptive multi-resolution UAV mapping missions."""
