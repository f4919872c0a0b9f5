"""The package's version, at the bottom of the stages so that any stage can record it."""

__version__ = "0.1.0"
