"""subscene: turn a video of independently moving objects into one static subscene per object."""

__version__ = "0.1.0"
