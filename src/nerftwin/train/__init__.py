"""Training a radiance model: ray batches, losses, the loop with checkpoints, resume and curves."""
