"""Volume rendering: ray samplers, compositing (Eqs. 7–10), the scene frame and chunked rendering."""
