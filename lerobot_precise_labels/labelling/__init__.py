"""Labelling: estimate the painted gripper's pose and opening from fused RGB-D, per frame."""
