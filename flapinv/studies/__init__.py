"""The paper's comparison: benchmark table and figures, ASL ablations, hyperparameter sweeps."""
