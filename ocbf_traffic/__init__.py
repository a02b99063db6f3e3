"""ocbf-traffic: OCBF coordination of connected automated vehicles co-simulated with SUMO."""

__version__ = "0.1.0"
