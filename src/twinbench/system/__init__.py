"""The simulated system: plants, sensors, controllers and faults."""
