"""Training of the learned parts (the mask segmenter, MM-Recon) on synthetic data; never imported by inference."""
