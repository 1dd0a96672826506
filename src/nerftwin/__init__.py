"""nerftwin: a handheld video to a clean, measured digital twin with neural radiance fields."""

__version__ = "0.1.0"
