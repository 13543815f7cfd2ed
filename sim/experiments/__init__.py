"""The paper's experiment: protocols of missions, flown in process or on Ray, tabulated and drawn."""
