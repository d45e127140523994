"""File formats: robomimic/MimicGen HDF5 demonstrations."""
