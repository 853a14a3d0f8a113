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


def clutter_range(text: str) -> tuple[int, int]:
    """`--clutter`: "K" or "LO-HI" -> (fewest, most) neighbours; argparse reports a bad value in one line."""
    import argparse

    parts = text.split("-")
    try:
        lo, hi = (int(parts[0]), int(parts[-1])) if len(parts) <= 2 else (None, None)
    except ValueError:
        lo = hi = None
    if lo is None or hi is None or not 0 <= lo <= hi:
        raise argparse.ArgumentTypeError(f"expected K or LO-HI with 0 <= LO <= HI, got {text!r}")
    return lo, hi


def parse_sampler_steps(text: str) -> tuple[int, int]:
    """`--sampler-steps`: "3,2" -> (3, 2) DFM and CFM sampler steps, each >= 1; argparse reports a bad value in one line."""
    import argparse

    try:
        dfm, cfm = (int(v) for v in text.split(","))
    except ValueError:
        dfm = cfm = 0
    if dfm < 1 or cfm < 1:
        raise argparse.ArgumentTypeError(f"needs DFM,CFM, two integers >= 1, e.g. 3,2. Got {text!r}.")
    return dfm, cfm


def tracking_option(args) -> dict:
    """`--tracking` / `--no-tracking` as `EpisodeConfig` keywords: {} (the config's default,
    tracking) when neither was given. Asked explicitly of another estimator than flow6d, a
    one-line error: the oracle and the regression baseline have no prior to track from."""
    if args.tracking is None:
        return {}
    if args.tracking and args.estimator != "flow6d":
        raise ValueError(f"--tracking needs --estimator flow6d, not {args.estimator!r}.")
    return {"tracking": args.tracking}


def _frame(text: str) -> tuple[float, ...]:
    import argparse

    try:
        values = tuple(float(v) for v in text.replace(",", " ").split())
    except ValueError:
        values = ()
    if len(values) != 6:
        raise argparse.ArgumentTypeError(f"--object-frame needs 6 numbers 'x y z roll pitch yaw'. Got {text!r}.")
    return values


def add_object_arguments(p, use: str) -> None:
    """`--object`, `--object-frame`, `--object-scale`, `--object-collision`: a user's URDF or mesh as the category's
    instance (`use` says where it goes, for the help text)."""
    from pathlib import Path

    p.add_argument("--object", type=Path, default=None,
                   help=f"a user URDF or mesh (OBJ/STL/PLY) to use as {use}")
    p.add_argument("--object-frame", type=_frame, default=(0.0,) * 6, metavar='"X Y Z ROLL PITCH YAW"',
                   help="pose of the category's canonical frame in the file's coordinates (m, rad)")
    p.add_argument("--object-scale", type=float, default=1.0,
                   help="metres per file unit, e.g. 0.001 for millimetres (default: 1)")
    p.add_argument("--object-collision", choices=("hull", "coacd"), default="hull",
                   help="convex collision pieces of a concave mesh: one hull per connected component, or "
                        "CoACD's decomposition (pip install -e \".[coacd]\") (default: hull)")


def user_object(args):
    """The `UserObject` of `add_object_arguments`' flags, or None without `--object`."""
    if args.object_scale <= 0:
        raise ValueError(f"--object-scale must be positive. Got {args.object_scale}.")
    if args.object is None:
        return None
    from sim.categories import UserObject

    return UserObject(str(args.object.resolve()), tuple(args.object_frame), args.object_scale, args.object_collision)


def episode_user_object(args, categories):
    """Episodes' `--object`: its `UserObject`, built once into the episode cache now so that a bad
    file fails in one line before any episode runs; None without `--object`."""
    user = user_object(args)
    if user is None:
        return None
    if len(categories) != 1:
        raise ValueError(f"--object stands for one category's instances; give one --categories, not {len(categories)}.")
    from grasping.scene import default_cache_dir

    user.load(categories[0], default_cache_dir())
    return user
