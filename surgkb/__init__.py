"""surgkb: knowledge-based automation of the peg-and-ring surgical task."""

__version__ = "0.1.0"
