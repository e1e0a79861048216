"""Simulation: the PyBullet World, vehicle dynamics, agents, the ground-truth driver, camera and labels."""
