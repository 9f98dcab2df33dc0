"""`robustness`: how much model error the design survives (Monte Carlo over the true plant)."""
