"""Marker that makes this data folder the package ``uvgrasp_assets`` in the wheel (see setup.py); no code."""
