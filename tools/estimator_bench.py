"""Speed of the pieces on this machine.

    python -m tools.estimator_bench [--threads 2] [--encoder default|sa1-norm|textbook|small]
    python -m tools.estimator_bench --latency --throughput [--hypotheses H] [--sampler-steps DFM,CFM] [--threads T] [--checkpoints mug,laptop]
    python -m tools.estimator_bench --latency --products [--hypotheses H] [--threads T]

Without `--latency` / `--throughput`: grouping ms per cloud, ms to prepare a training batch (what
`perception.stream` does for every batch), encoder ms at batch 1, Flow6D and regression s/step
at batch 128 (wall and CPU time: with `--threads 1` the CPU figure is what a step costs on a
shared machine) beside the step's matmul GFLOP and the time they would take at
the machine's measured matmul rate (the floor for the same network), and end-to-end estimator
ms at batch 1, on synthetic clouds.

`--latency`: for every shipped checkpoint (Flow6D and regression), batch-1 ms per stage
(median of repeats; wall time, plus the process CPU time of the whole call, which a loaded
machine inflates less). `--throughput`: objects/s at B = 1, 8 and 32 (wall and per CPU second),
the model's FLOPs per object (`torch.utils.flop_counter`), the machine's measured float32 matmul
GFLOP/s at the same thread count, and the ratio of the achieved FLOP rate to it. `--products`:
the matrix products of one estimate replayed back to back on fresh inputs of the same shapes and
strides, nothing between them (batch-1 ms with `--latency`, objects/s at B = 32 with
`--throughput`): what the products alone cost with the kernels torch ships here, a floor for the
method at that pooling. Clouds come
from `--data ROOT/<category>-test` when that folder exists, else from `perception.synthetic`
scaled to the category's size (the arithmetic does not depend on the content).
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from torch.utils._python_dispatch import TorchDispatchMode

from perception.config import EncoderConfig, Flow6DConfig, RegressionConfig, TrainConfig
from perception.encoder import PointNet2Encoder
from perception.estimator import Flow6DEstimator
from perception.processor import cloud_extent, compute_grouping, prepare_dataset, to_torch
from perception.synthetic import make_laptop_samples, make_samples
from perception.train import build_model

ENCODERS = {
    "default": EncoderConfig(),
    # The default with BatchNorm back in SA1 (what checkpoints before `sa1_norm` used).
    "sa1-norm": EncoderConfig(sa1_norm=True),
    # The classic PointNet++ SSG sizes (512 / 128 centroids, radius groups of 32 / 64 points).
    "textbook": EncoderConfig(sa1_centroids=512, sa1_neighbors=32, sa1_mlp=(64, 64, 128), sa2_centroids=128,
                              sa2_neighbors=64, sa2_mlp=(128, 128, 256), global_mlp=(256, 512, 1024)),
    "small": EncoderConfig(sa1_centroids=64, sa1_neighbors=16, sa1_mlp=(32, 64), sa2_centroids=16, sa2_neighbors=8,
                           sa2_mlp=(128,), global_mlp=(256,)),
}
BATCHES = (1, 8, 32)
STAGE_COLUMNS = ("preprocess", "encoder", "dfm", "cfm", "joints", "pool", "total")


def training_step(model_type: str, enc: EncoderConfig, data: Any, batch: Any) -> tuple[Callable[[], None], torch.nn.Module]:
    """One optimizer step of a fresh `model_type` ("flow6d" or "regression") on `batch`, as a
    closure, and the model it trains."""
    cfg = TrainConfig(out="-", model=model_type, flow6d=Flow6DConfig(encoder=enc), regression=RegressionConfig(encoder=enc),
                      minutes=1)
    model = build_model(cfg, data).train()
    opt = torch.optim.AdamW(model.parameters(), lr=5e-4)

    def step() -> None:
        loss, _ = model.compute_loss(batch)  # type: ignore[operator]
        opt.zero_grad()
        loss.backward()
        opt.step()

    return step, model


def step_gflop(step: Callable[[], None]) -> float:
    """The matmul GFLOP of one call of `step` that `torch.utils.flop_counter` counts (forward and backward)."""
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as counter:
        step()
    return counter.get_total_flops() / 1e9


def _median_ms(fn, repeats: int, clock=time.perf_counter) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t = clock()
        fn()
        times.append((clock() - t) * 1e3)
    return float(np.median(times))


def _clouds(n: int, num_points: int) -> list[dict]:
    return make_samples(n, seed=0, category="mug", num_points=num_points)


# -- training and pieces (the original benchmark) ----------------------------------------------------

def train_bench(args: argparse.Namespace) -> None:
    if not args.default_heap:
        from sim.lifetime import keep_freed_heap

        keep_freed_heap()  # as `flow6d train` does
    enc = ENCODERS[args.encoder]
    samples = _clouds(args.batch, enc.num_points)
    pts = samples[0]["points"].astype(np.float32)
    print(f"encoder={args.encoder} threads={args.threads} params={sum(p.numel() for p in PointNet2Encoder(enc).parameters())}")
    print(f"grouping (FPS + kNN) per cloud: {_median_ms(lambda: compute_grouping(pts, enc), 20):.2f} ms")
    # What a streamed training batch costs to prepare (perception.stream prepares every batch so).
    ms = _median_ms(lambda: prepare_dataset(samples, "gravity", enc), 5)
    print(f"preparing a training batch of {args.batch} (prepare_dataset): {ms:.1f} ms")

    data = prepare_dataset(samples, "gravity", enc)
    batch = to_torch(data)
    one = {k: v[:1] for k, v in batch.items()}
    e = PointNet2Encoder(enc).eval()
    keys = ("idx1", "nbr1", "idx2", "nbr2")
    with torch.no_grad():
        ms = _median_ms(lambda: e(one["points"], *[one[k] for k in keys]), 20)
    print(f"encoder forward, batch 1: {ms:.2f} ms")

    gflops = matmul_gflops(args.threads)
    print(f"matmul {gflops:.1f} GFLOP/s (float32, 512 x 512, best of 20)")
    for model_type in ("flow6d", "regression"):
        step, model = training_step(model_type, enc, data, batch)
        s = _median_ms(step, args.steps) / 1e3
        # CPU time of this process: what the step costs whatever else shares the machine.
        cpu = _median_ms(step, args.steps, time.process_time) / 1e3
        work = step_gflop(step)
        print(f"{model_type} train step, batch {args.batch}: {s:.2f} s wall, {cpu:.2f} CPU s, "
              f"{args.batch / s:.0f} samples/s  (params {sum(p.numel() for p in model.parameters())}; "
              f"{work:.1f} GFLOP in matmuls, {work / gflops:.2f} s at the matmul rate)")
        est = Flow6DEstimator(model.eval())
        timings = []
        for i in range(15):
            cloud = samples[i % len(samples)]
            timings.append(est.estimate(cloud["points"], T_world_cam=cloud["T_world_cam"], seed=i).timings_ms)
        med = {k: float(np.median([t[k] for t in timings[3:]])) for k in timings[0]}
        print(f"{model_type} estimate, batch 1 (median ms): " + "  ".join(f"{k} {v:.2f}" for k, v in med.items()))


# -- estimator speed -------------------------------------------------------------------------------

def matmul_gflops(threads: int, n: int = 512, repeats: int = 20) -> float:
    """The machine's float32 matmul rate at the current thread count: best of `repeats` n x n products."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    out = torch.empty(n, n)
    for _ in range(3):
        torch.mm(a, b, out=out)
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        torch.mm(a, b, out=out)
        best = min(best, time.perf_counter() - t)
    return 2 * n**3 / best / 1e9


def bench_clouds(category: str, n: int, data_root: Path | None) -> tuple[list[np.ndarray], np.ndarray, str]:
    """n clouds of `category` and their camera poses: real test samples when available, else synthetic."""
    if data_root is not None and (data_root / f"{category}-test").is_dir():
        from sim.dataset import load

        data = load(data_root / f"{category}-test")
        picks = [data[i % len(data)] for i in range(n)]
        return [np.asarray(s["points"]) for s in picks], np.stack([s["T_world_cam"] for s in picks]), str(data_root / f"{category}-test")
    from sim.categories import get_category

    spec = get_category(category)
    if spec.num_joints:
        samples = make_laptop_samples(n, seed=0, num_points=1024)
    else:
        samples = make_samples(n, seed=0, category="box" if category == "box" else "mug", num_points=1024)
    target = float(np.mean(spec.size_m))
    clouds = []
    for s in samples:
        p = np.asarray(s["points"], dtype=np.float64)
        c = p.mean(0)
        clouds.append(((p - c) * (target / cloud_extent(p)) + c).astype(np.float32))
    return clouds, np.stack([s["T_world_cam"] for s in samples]), "synthetic"


def flops_per_object(est: Flow6DEstimator, cloud: np.ndarray, T_world_cam: np.ndarray, hypotheses: int | None) -> float:
    """FLOPs that `torch.utils.flop_counter` counts for one object at batch 1 (matmuls and convolutions),
    after one uncounted call: what the heads compute once per weight version (their bin table and
    time projections, `perception.weight_cache`) is not part of an estimate's cost."""
    from torch.utils.flop_counter import FlopCounterMode

    est.estimate(cloud, T_world_cam=T_world_cam, hypotheses=hypotheses)
    with FlopCounterMode(display=False) as counter:
        est.estimate(cloud, T_world_cam=T_world_cam, hypotheses=hypotheses)
    return float(counter.get_total_flops())


# Under a Python dispatch mode `linear` and `matmul` arrive whole (their decompositions run
# inside the recorded call, unseen), beside the products called directly.
# The encoder's buffered inference writes its products into kept buffers (the `out` overloads).
_PRODUCTS = (torch.ops.aten.linear.default, torch.ops.aten.matmul.default, torch.ops.aten.mm.default,
             torch.ops.aten.addmm.default, torch.ops.aten.bmm.default, torch.ops.aten.baddbmm.default,
             torch.ops.aten.einsum.default, torch.ops.aten.mm.out, torch.ops.aten.addmm.out,
             torch.ops.aten.bmm.out, torch.ops.aten.baddbmm.out)


class _ProductRecorder(TorchDispatchMode):
    """Records every matrix product (op, each tensor argument's shape and strides, the rest) that
    runs under it."""

    def __init__(self) -> None:
        super().__init__()
        self.calls: list[tuple[Any, list[Any], dict[str, Any]]] = []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        if func in _PRODUCTS:
            self.calls.append((func, [_layout(a) for a in args], {k: _layout(v) for k, v in kwargs.items()}))
        return func(*args, **kwargs)


def _layout(arg: Any) -> Any:
    """A tensor argument (or a list of them, einsum's) as its (shape, strides, dtype)."""
    if isinstance(arg, torch.Tensor):
        return arg.shape, arg.stride(), arg.dtype
    if isinstance(arg, (list, tuple)) and arg and all(isinstance(a, torch.Tensor) for a in arg):
        return [_layout(a) for a in arg]
    return arg


def _rebuilt(arg: Any) -> Any:
    if isinstance(arg, list):
        return [_rebuilt(a) for a in arg]
    if isinstance(arg, tuple) and len(arg) == 3 and isinstance(arg[2], torch.dtype):
        return _fresh(*arg)
    return arg


def _fresh(shape: torch.Size, stride: tuple[int, ...], dtype: torch.dtype) -> torch.Tensor:
    """Random values laid out with the given shape and strides (transposed and broadcast views too)."""
    size = 1 + sum((n - 1) * st for n, st in zip(shape, stride)) if all(shape) else 0
    return torch.randn(size, dtype=dtype).as_strided(shape, stride)


def record_products(fn: Callable[[], object]) -> list[tuple[Any, list[Any], dict[str, Any]]]:
    """The matrix products `fn()` runs, each as (op, its arguments with every tensor replaced by
    fresh random values of the same shape, strides and dtype, its keyword arguments)."""
    recorder = _ProductRecorder()
    with torch.inference_mode(), recorder:
        fn()
    return [(func, [_rebuilt(a) for a in args], {k: _rebuilt(v) for k, v in kwargs.items()})
            for func, args, kwargs in recorder.calls]


def product_ms(est: Flow6DEstimator, cloud: np.ndarray | list[np.ndarray], T_world_cam: np.ndarray,
               hypotheses: int | None, repeats: int) -> tuple[float, int]:
    """The matrix products one estimate runs (of a cloud (N, 3) with its (4, 4) camera pose, or a
    batch: a list of B clouds, (B, 4, 4) poses), replayed back to back with nothing between them:
    median ms over `repeats`, and their count. What the products alone cost with the kernels torch
    ships on this machine."""
    calls = record_products(lambda: est.estimate(cloud, T_world_cam=T_world_cam, hypotheses=hypotheses))

    def replay() -> None:
        for func, args, kwargs in calls:
            func(*args, **kwargs)

    with torch.inference_mode():
        wall, _ = _timed(replay, repeats)
    return wall * 1e3, len(calls)


def paired_flop_ratio(fn: Callable[[], object], flops: float, threads: int, repeats: int) -> tuple[float, float, float, float]:
    """`fn` (`flops` matmul FLOPs a call) timed `repeats` times after one warm-up, each call right
    after a short measurement of the matmul rate (`matmul_gflops`, best of 5): this virtual
    machine's speed drifts by a factor of two within minutes, and a rate measured once per run
    made the ratio follow the drift. Returns the median wall and CPU seconds of a call, the median
    of the calls' achieved FLOP rate over their paired matmul rate, and the median matmul GFLOP/s."""
    fn()
    wall, cpu, ratios, rates = [], [], [], []
    for _ in range(repeats):
        rate = matmul_gflops(threads, repeats=5)
        w, c = time.perf_counter(), time.process_time()
        fn()
        cpu.append(time.process_time() - c)
        wall.append(time.perf_counter() - w)
        ratios.append(flops / wall[-1] / (rate * 1e9))
        rates.append(rate)
    return float(np.median(wall)), float(np.median(cpu)), float(np.median(ratios)), float(np.median(rates))


def _timed(fn: Callable[[], object], repeats: int) -> tuple[float, float]:
    """Median wall and median process CPU seconds of `fn` over `repeats` calls, after one warm-up."""
    fn()
    wall, cpu = [], []
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        fn()
        cpu.append(time.process_time() - c)
        wall.append(time.perf_counter() - w)
    return float(np.median(wall)), float(np.median(cpu))


def latency_row(est: Flow6DEstimator, clouds: list[np.ndarray], Tw: np.ndarray, hypotheses: int | None,
                repeats: int) -> dict[str, float]:
    """Batch-1 median ms per stage (wall, from the estimator's timings) and the CPU ms of a whole call."""
    stages: dict[str, list[float]] = {k: [] for k in STAGE_COLUMNS}
    cpu = []
    est.estimate(clouds[0], T_world_cam=Tw[0], hypotheses=hypotheses)
    for i in range(repeats):
        c = time.process_time()
        pose = est.estimate(clouds[i % len(clouds)], T_world_cam=Tw[i % len(clouds)], hypotheses=hypotheses, seed=i)
        cpu.append((time.process_time() - c) * 1e3)
        for k in STAGE_COLUMNS:
            stages[k].append(pose.timings_ms.get(k, 0.0))
    row = {k: float(np.median(v)) for k, v in stages.items()}
    row["cpu_total"] = float(np.median(cpu))
    return row


def speed_bench(args: argparse.Namespace) -> None:
    from assets import CHECKPOINT_DIR

    names = sorted(p.stem for p in Path(CHECKPOINT_DIR).glob("*.pt"))
    if args.checkpoints:
        wanted = set(args.checkpoints.split(","))
        names = [n for n in names if n in wanted or n.removesuffix("-regression") in wanted]
    gflops = matmul_gflops(args.threads)
    H = args.hypotheses
    steps = "checkpoint default" if args.sampler_steps is None else "%d,%d" % args.sampler_steps
    print(f"threads={args.threads} hypotheses={'checkpoint default' if H is None else H} sampler steps={steps} "
          f"matmul {gflops:.1f} GFLOP/s (float32, 512 x 512, best of 20)")
    if args.latency:
        print("\nbatch 1, median ms (wall per stage; cpu = process CPU ms of the whole call)")
        print(f"{'checkpoint':<22}" + "".join(f"{k:>11}" for k in STAGE_COLUMNS) + f"{'cpu':>11}"
              + (f"{'products':>11}{'count':>7}" if args.products else "") + "  clouds")
    rows = []
    for name in names:
        est = Flow6DEstimator.from_checkpoint(Path(CHECKPOINT_DIR) / f"{name}.pt")
        if args.sampler_steps is not None and est.sampler_steps is not None:
            est.set_sampler_steps(*args.sampler_steps)
        clouds, Tw, source = bench_clouds(est.category, max(BATCHES), args.data)
        if args.latency:
            r = latency_row(est, clouds, Tw, H, args.repeats)
            extra = ""
            if args.products:
                ms, count = product_ms(est, clouds[0], Tw[0], H, args.repeats)
                extra = f"{ms:>11.2f}{count:>7}"
            print(f"{name:<22}" + "".join(f"{r[k]:>11.2f}" for k in STAGE_COLUMNS) + f"{r['cpu_total']:>11.2f}{extra}  {source}")
        if args.throughput:
            rows.append((name, est, clouds, Tw))
    if not args.throughput:
        return
    print("\nobjects/s (wall; in brackets per CPU second), FLOPs per object; at B=32, each call paired with a"
          " matmul-rate measurement just before it: the median rate (GFLOP/s), the limit it implies and the"
          " median of the calls' achieved FLOP rate / their rate"
          + ("; the B=32 estimate's products alone, objects/s" if args.products else ""))
    print(f"{'checkpoint':<22}" + "".join(f"{'B=' + str(b):>18}" for b in BATCHES)
          + f"{'MFLOP/obj':>11}{'matmul':>8}{'limit obj/s':>13}{'B=32 ratio':>12}"
          + (f"{'products':>10}" if args.products else ""))
    for name, est, clouds, Tw in rows:
        flops = flops_per_object(est, clouds[0], Tw[0], H)
        cells = []
        for b in BATCHES:
            reps = max(3, args.repeats // b)
            call = lambda: est.estimate(clouds[:b], T_world_cam=Tw[:b], hypotheses=H)  # noqa: E731
            if b == BATCHES[-1]:
                wall, cpu, ratio, rate = paired_flop_ratio(call, b * flops, args.threads, reps)
            else:
                wall, cpu = _timed(call, reps)
            cells.append(f"{b / wall:>9.0f} ({b / max(cpu, 1e-9):>5.0f})")
        limit = rate * 1e9 / flops if flops else float("inf")
        extra = ""
        if args.products:
            b = BATCHES[-1]
            ms, _ = product_ms(est, clouds[:b], Tw[:b], H, max(3, args.repeats // b))
            extra = f"{b / (ms / 1e3):>10.0f}"
        print(f"{name:<22}" + "".join(f"{c:>18}" for c in cells) + f"{flops / 1e6:>11.1f}{rate:>8.1f}{limit:>13.0f}"
              f"{ratio:>11.1%}{extra}")


def _sampler_steps(text: str) -> tuple[int, int]:
    # Imported here: scripts/estimator_ab.sh runs this file in older checkouts, which lack it.
    from flow6d_cli import parse_sampler_steps

    return parse_sampler_steps(text)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--encoder", choices=sorted(ENCODERS), default="default")
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--latency", action="store_true", help="batch-1 ms per stage for every shipped checkpoint")
    ap.add_argument("--products", action="store_true",
                    help="the estimates' matrix products alone, replayed back to back: batch-1 ms and count "
                         "(with --latency), objects/s at B=32 (with --throughput)")
    ap.add_argument("--throughput", action="store_true", help="objects/s at B = 1, 8, 32 and FLOPs against the matmul rate")
    ap.add_argument("--hypotheses", type=int, default=None, metavar="H", help="pooled runs per cloud (default: each checkpoint's)")
    ap.add_argument("--sampler-steps", type=_sampler_steps, default=None, metavar="DFM,CFM",
                    help="Flow6D's DFM and CFM sampler steps (default: each checkpoint's, 10,10)")
    ap.add_argument("--checkpoints", default="", help="comma-separated checkpoint stems or categories (default: all shipped)")
    ap.add_argument("--data", type=Path, default=Path("data"), help="folder holding <category>-test sets (default: data)")
    ap.add_argument("--default-heap", action="store_true",
                    help="time the training steps with glibc's default heap settings (flow6d train changes them)")
    ap.add_argument("--repeats", type=int, default=30, help="batch-1 calls per checkpoint for the medians")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    if args.latency or args.throughput:
        speed_bench(args)
    else:
        train_bench(args)


if __name__ == "__main__":
    main()
