"""Simulator: procedural object categories, a PyBullet world, a depth camera and the dataset writer."""
