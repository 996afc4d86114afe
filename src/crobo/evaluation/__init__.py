"""Evaluations of frozen encoders: behavior cloning, straightness, reconstruction, probes."""
