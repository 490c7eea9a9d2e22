"""Fault-tolerant thermal control of steam-turbine shell deflections."""
