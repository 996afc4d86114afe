"""Behavior cloning with a frozen encoder: one core, two suites (DMC, Franka Kitchen)."""
