"""Scripts, reports and diagnostics around the library: benches, ablations, floors, report tables.

Each module runs as `python -m tools.NAME` from the repository root. The library packages
(sim, perception, grasping, recording, flow6d_cli) never import from here.
"""
