"""The `flow6d` command line: thin wrappers that wire sim, perception, grasping and recording."""
