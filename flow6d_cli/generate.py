"""`flow6d generate`: render a labelled synthetic dataset of one category."""
from __future__ import annotations

from flow6d_cli import SUBCOMMANDS, add_object_arguments, user_object

import argparse
import dataclasses
from pathlib import Path
from typing import Callable

from tqdm import tqdm

from sim.categories import CATEGORIES, get_category
from sim.generate import GenerationConfig, RenderedSample, generate, hard_config, prepare_output
from sim.masks import MaskErrorConfig
from sim.noise import DepthNoiseConfig
from sim.scene import ClutterConfig


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "generate",
        help=SUBCOMMANDS["generate"],
        description=(
            "Render random tabletop scenes of one category with a D435-like depth camera and write labelled "
            "point clouds as .npz shards with a manifest. Rerunning the same command resumes."
        ),
    )
    p.add_argument("--category", required=True, help=f"one of: {', '.join(CATEGORIES)}")
    p.add_argument("--split", choices=("train", "test"), default="train",
                   help="instance-id space: test instances are never seen in training (default: train)")
    p.add_argument("--num", type=int, required=True, help="number of samples")
    p.add_argument("--seed", type=int, default=0, help="seed of every random choice (default: 0)")
    p.add_argument("--out", type=Path, required=True, help="dataset folder (created; resumed if it exists)")
    p.add_argument("--workers", type=int, default=1, help="rendering processes (default: 1)")
    p.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                   help="render the shards as Ray tasks: on a local Ray without ADDRESS, else on the cluster at "
                        "ADDRESS, with --out on storage every node sees (pip install -e \".[ray]\"); replaces --workers")
    p.add_argument("--points", type=int, default=None,
                   help="points per sample (default: 1024 rigid, 2048 articulated)")
    p.add_argument("--noise", choices=("on", "off"), default="on", help="depth-noise model (default: on)")
    p.add_argument("--scene", choices=("single", "hard"), default="single",
                   help="single: one upright object per view; hard: 2-6 settled objects of any categories, "
                        "about 30%% of rigid ones toppled, mask errors on, camera elevation 5-88 deg and "
                        "distance up to 1.6 m (default: single)")
    p.add_argument("--mask-errors", choices=("on", "off"), default=None,
                   help="instance-mask error model (default: on for --scene hard, off for single)")
    p.add_argument("--toppled-fraction", type=float, default=None,
                   help=f"hard: fraction of rigid objects dropped in a random orientation "
                        f"(default: {ClutterConfig.toppled_fraction})")
    p.add_argument("--objects", type=int, nargs=2, default=None, metavar=("MIN", "MAX"),
                   help="hard: objects per scene, the target included (default: 2 6)")
    p.add_argument("--instances", type=int, default=GenerationConfig.num_instances,
                   help=f"size of the split's instance pool (default: {GenerationConfig.num_instances})")
    p.add_argument("--shard-size", type=int, default=GenerationConfig.shard_size,
                   help=f"samples per shard (default: {GenerationConfig.shard_size})")
    p.add_argument("--closed-fraction", type=float, default=0.0,
                   help="articulated: fraction of samples with every joint in the lowest 10%% of its range, "
                        "as open tasks start (default: 0, all uniform)")
    p.add_argument("--cache-dir", type=Path, default=None,
                   help="where instance URDFs and meshes are cached (default: OUT/objects)")
    add_object_arguments(p, "the category's only instance")
    p.add_argument("--format", choices=("npz", "bop"), default="npz",
                   help="npz: labelled point-cloud shards (training data); bop: the same scenes as BOP "
                        "scenes (RGB, 16-bit depth, masks, NOCS maps, poses of every object part, models in mm; "
                        "docs/bop.md) (default: npz)")
    p.add_argument("--record", type=Path, default=None, metavar="FILE.rrd",
                   help="also write a rerun recording of the generated samples")
    p.add_argument("--spawn", action="store_true", help="stream the recording to a rerun viewer (needs a display)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    user = user_object(args)
    if args.workers < 1:
        raise ValueError(f"--workers must be at least 1. Got {args.workers}.")
    if args.scene == "single" and (args.toppled_fraction is not None or args.objects is not None):
        raise ValueError("--toppled-fraction and --objects apply to --scene hard only.")
    make = hard_config if args.scene == "hard" else GenerationConfig
    extra = {}
    if args.mask_errors is not None:
        extra["mask_errors"] = MaskErrorConfig(enabled=args.mask_errors == "on")
    if args.toppled_fraction is not None:
        if not 0.0 <= args.toppled_fraction <= 1.0:
            raise ValueError(f"--toppled-fraction must be in [0, 1]. Got {args.toppled_fraction}.")
        extra["clutter"] = dataclasses.replace(ClutterConfig(), toppled_fraction=args.toppled_fraction)
    if args.objects is not None:
        extra["num_objects"] = tuple(args.objects)
    config = make(
        category=args.category,
        split=args.split,
        num=args.num,
        seed=args.seed,
        points=args.points,
        shard_size=args.shard_size,
        num_instances=args.instances,
        closed_fraction=args.closed_fraction,
        noise=DepthNoiseConfig(enabled=args.noise == "on"),
        user_object=user,
        **extra,
    )
    if args.format == "bop":
        return _run_bop(args, config)
    cache_dir = prepare_output(config, args.out, args.cache_dir)  # bad input fails before the progress bar
    recorder = None
    on_sample: Callable[[int, RenderedSample], None] | None = None
    if args.record is not None or args.spawn:
        from recording import log_sample, open_recorder

        recorder = open_recorder(save=args.record, spawn=args.spawn, name=f"generate {config.category}/{config.split}",
                                 kind="generate")
        part_names = list(get_category(config.category).part_names)

        def log_rendered(index: int, rendered: RenderedSample) -> None:
            log_sample(recorder, rendered.sample, depth=rendered.depth_noisy, seg=rendered.part_seg,
                       index=index, part_names=part_names)

        on_sample = log_rendered
    with tqdm(total=config.num, unit="sample", desc=f"generate {config.category}/{config.split}") as bar:
        try:
            manifest = generate(config, args.out, workers=args.workers, cache_dir=cache_dir, ray=args.ray,
                                on_sample=on_sample, progress=bar.update)
        finally:
            if recorder is not None:
                recorder.close()
    print(f"wrote {manifest['num_samples']} samples in {len(manifest['shards'])} shards to {args.out}")
    if args.record is not None:
        print(f"recording: {args.record}")
    return 0


def _run_bop(args: argparse.Namespace, config: GenerationConfig) -> int:
    from sim.bop import export_bop, prepare_bop

    if args.record is not None or args.spawn:
        raise ValueError("--record and --spawn apply to --format npz only.")
    prepare_bop(config, args.out, args.cache_dir)  # bad input fails before the progress bar
    with tqdm(total=config.num, unit="image", desc=f"generate {config.category}/{config.split} (BOP)") as bar:
        manifest = export_bop(config, args.out, workers=args.workers, cache_dir=args.cache_dir, progress=bar.update,
                              ray=args.ray)
    scenes = len(manifest["scenes"])
    print(f"wrote {config.num} images in {scenes} BOP scene{'s' if scenes != 1 else ''} to {args.out}")
    return 0
