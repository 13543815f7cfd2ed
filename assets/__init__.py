"""Data files shipped with the simulator: the vehicle profiles and the ERFNet weights with their
metadata. Installed as the package `sim.assets` (see pyproject.toml) and found through
sim.core.resources, in editable and non-editable installs alike."""
