"""Synthetic samples for the tests: the generators live in `perception.synthetic` (the speed
benchmark uses them too, and a library module must not import tests/)."""
from perception.synthetic import make_laptop_sample, make_laptop_samples, make_sample, make_samples

__all__ = ["make_laptop_sample", "make_laptop_samples", "make_sample", "make_samples"]
