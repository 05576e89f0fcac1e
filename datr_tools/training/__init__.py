"""Training of the learned parts (mask refiner, MM-Recon) on synthetic data; never imported by inference."""
