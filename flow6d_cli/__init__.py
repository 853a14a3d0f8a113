"""The `flow6d` command line: thin wrappers that wire sim, perception, grasping and recording."""

# Each subcommand's module and its one-line summary. `flow6d --help` and `--version` read only
# this; a subcommand's module (and torch, pybullet, trimesh behind it) is imported when it runs.
SUBCOMMANDS: dict[str, str] = {
    "generate": "render a synthetic dataset of one category",
    "train": "train a Flow6D or regression checkpoint on a generated dataset",
    "evaluate": "evaluate a checkpoint on a dataset: pose accuracy, size error, per-stage latency",
    "episode": "run one closed-loop grasp episode",
    "benchmark": "success rates of many seeded grasp episodes",
}
