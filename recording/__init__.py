"""Thin rerun logging for all three packages; the only place that imports rerun."""
