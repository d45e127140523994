"""Conversion: robosuite / MimicGen demonstration files -> LeRobot v3 datasets with calibrated RGB-D."""
