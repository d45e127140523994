"""Mixing TD and HD datasets into one training dataset."""
