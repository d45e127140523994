"""Scripted waypoint demonstrators, one per task, working on both arms."""
