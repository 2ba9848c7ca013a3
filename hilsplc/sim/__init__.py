"""Simulated station: plant models (soil, wheel, carriage) used in place of hardware."""
