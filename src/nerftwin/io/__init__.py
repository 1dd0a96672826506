"""File formats: PLY clouds, transforms.json (nerfstudio / instant-ngp / Blender), LLFF, images, video."""
