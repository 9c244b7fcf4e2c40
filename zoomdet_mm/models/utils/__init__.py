"""Helpers shared by the model components: the per-forward grid binding and
FOVEA's map to the uniform canvas."""
