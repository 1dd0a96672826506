"""Capture: video and photos to posed frames (frames and quality, image masks, structure from motion, poses)."""
