"""Shared test set-up: importing the simulator first sets OpenMP's passive wait policy
(sim.core.threads) before any test module imports torch."""
import sim  # noqa: F401
