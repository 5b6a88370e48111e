"""fmrc: the open framework for the Formal Methods for Robotics Challenge."""

__version__ = "0.1.0"
