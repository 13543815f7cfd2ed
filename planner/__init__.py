"""Pure planning: coverage paths, descent plans, the GP decision function, strategies."""
