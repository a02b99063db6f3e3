"""The co-simulation: the step loop (SUMO in, controller, commands out) and its recorder."""
