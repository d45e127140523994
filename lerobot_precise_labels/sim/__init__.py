"""Simulation: the painted-gripper scenes, the camera rig and scripted demonstrations."""
