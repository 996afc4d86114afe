"""Simulated environments: DeepMind Control Suite tasks and Franka Kitchen single-task kitchens."""
