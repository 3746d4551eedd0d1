"""Training configs, the training loop, run directories and evaluation."""
