"""Speed and size of the three networks per preset (one thread by default).

Prints a table of forward (inference, no grad) and forward+backward (one
training step's loss, no optimiser) milliseconds, median over repeats, and the
parameter counts, plus the command that made it. Workloads:

* depth: inference on 1 frame with m sources; training on a batch of
  ``--depth-batch`` frames with the self-supervised loss (m previous + next).
* occupancy: inference on ``--proxies`` query points against a surface cloud of
  ``--surface`` points; training on ``--occ-batch`` queries (MSE).
* coverage: inference = draw N points in each of ``--cameras`` candidate
  frustums from the proxies + network + G(c), one batched call; training on
  4 cameras of one step with the coverage loss.

Example: python benchmarks/bench_models.py --presets cpu paper --threads 1
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from models.blocks import count_parameters  # noqa: E402
from models.config import ModelsConfig  # noqa: E402
from models.coverage_net import CoverageNet, coverage_gain, coverage_loss  # noqa: E402
from models.coverage_sampling import sample_in_frustums  # noqa: E402
from models.depth_loss import depth_loss  # noqa: E402
from models.depth_net import DepthNet  # noqa: E402
from models.geometry import intrinsics  # noqa: E402
from models.occupancy_net import OccupancyNet  # noqa: E402


def timed(fn, repeats, device):
    fn()  # warm-up
    samples = []
    for _ in range(repeats):
        if device.type == "cuda":
            torch.cuda.synchronize()
        start = time.perf_counter()
        fn()
        if device.type == "cuda":
            torch.cuda.synchronize()
        samples.append((time.perf_counter() - start) * 1000)
    return statistics.median(samples)


def load(name):
    document = yaml.safe_load((ROOT / "conf" / "preset" / f"{name}.yaml").read_text())
    return ModelsConfig.from_dict(document["models"]), document["camera"]


def poses(batch, count, device):
    p = torch.eye(4, device=device).expand(batch, count, 4, 4).clone()
    p[..., 0, 3] = torch.linspace(0, 0.05, count, device=device)
    return p


def bench_depth(cfg, camera, args, device):
    net = DepthNet(cfg.depth).to(device)
    H, W, m = camera["height"], camera["width"], cfg.depth.num_sources
    K1 = intrinsics(H, W, batch_shape=(1,), device=device)
    p = poses(1, m + 1, device)
    target, sources = torch.rand(1, 3, H, W, device=device), torch.rand(1, m, 3, H, W, device=device)

    def infer():
        with torch.no_grad():
            net.eval()(target, sources, p[:, 0], p[:, 1:], K1)

    B = args.depth_batch
    KB = intrinsics(H, W, batch_shape=(B,), device=device)
    pb = poses(B, m + 2, device)
    tb = torch.rand(B, 3, H, W, device=device)
    sb = torch.rand(B, m + 1, 3, H, W, device=device)

    def train():
        net.train()
        out = net(tb, sb[:, :m], pb[:, 0], pb[:, 1:m + 1], KB)
        loss = depth_loss(out, tb, sb, pb[:, 0], pb[:, 1:], KB, cfg.depth.d_min, cfg.depth.d_max)
        loss.total.backward()
        net.zero_grad(set_to_none=True)

    return (count_parameters(net), timed(infer, args.repeats, device),
            timed(train, max(1, args.repeats // 2), device),
            f"1 frame {W}x{H}, m={m}, D={cfg.depth.num_planes}", f"batch {B}")


def bench_occupancy(cfg, args, device, proxies, surface):
    net = OccupancyNet(cfg.occupancy).to(device)
    n_sh = cfg.history.num_coefficients
    q = torch.rand(1, proxies, 3, device=device) * 2 - 1
    s = torch.rand(1, surface, 3, device=device) * 2 - 1
    h = torch.randn(1, proxies, n_sh, device=device)
    counts = torch.tensor([surface], device=device)

    def infer():
        with torch.no_grad():
            net.eval()(q, s, counts, h)

    Q = args.occ_batch

    def train():
        out = net.train()(q[:, :Q], s, counts, h[:, :Q])
        ((out - 0.5) ** 2).mean().backward()
        net.zero_grad(set_to_none=True)

    return (count_parameters(net), timed(infer, args.repeats, device),
            timed(train, args.repeats, device),
            f"{proxies} queries, {surface} surface pts", f"{Q} queries")


def bench_coverage(cfg, camera, args, device, proxies):
    net = CoverageNet(cfg.coverage).to(device)
    n_sh, N = cfg.history.num_coefficients, cfg.coverage.num_samples
    H, W = camera["height"], camera["width"]
    points = torch.rand(proxies, 3, device=device) * 2 - 1
    occupancy = torch.rand(proxies, device=device)
    history = torch.randn(proxies, n_sh, device=device)
    K = intrinsics(H, W, device=device)
    generator = torch.Generator(device=device).manual_seed(0)

    def gains(cameras, grad):
        cams = poses(1, cameras, device)[0]
        draws = sample_in_frustums(points, occupancy, cams, K, H, W, N,
                                   cfg.coverage.occupancy_threshold, generator)
        tokens = torch.cat([draws.points, draws.occupancy[..., None]], -1)[None]
        centres = cams[None, :, :3, 3]
        with torch.set_grad_enabled(grad):
            out = net(tokens, history[draws.indices][None], centres, draws.valid[None])
            return coverage_gain(out.visibility, tokens[..., :3], centres, draws.volume[None],
                                 cfg.coverage.tau, draws.valid[None])

    def infer():
        net.eval()
        gains(args.cameras, False)

    def train():
        net.train()
        g = gains(4, True)
        coverage_loss(g, torch.rand_like(g)).backward()
        net.zero_grad(set_to_none=True)

    return (count_parameters(net), timed(infer, args.repeats, device),
            timed(train, args.repeats, device),
            f"{args.cameras} cameras x N={N} (+sampling from {proxies} proxies)", "4 cameras")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--presets", nargs="+", default=["cpu", "paper"])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--depth-batch", type=int, default=4)
    parser.add_argument("--occ-batch", type=int, default=2048)
    parser.add_argument("--cameras", type=int, default=30)
    parser.add_argument("--proxies", type=int, nargs="+", default=None,
                        help="per preset (default: cpu 16384, paper 100000, tiny 2000)")
    parser.add_argument("--surface", type=int, nargs="+", default=None,
                        help="per preset (default: cpu 8192, paper 50000, tiny 1000)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    defaults_proxies = {"tiny": 2000, "cpu": 16384, "paper": 100000}
    defaults_surface = {"tiny": 1000, "cpu": 8192, "paper": 50000}
    rows = []
    for i, name in enumerate(args.presets):
        cfg, camera = load(name)
        proxies = args.proxies[i] if args.proxies else defaults_proxies.get(name, 16384)
        surface = args.surface[i] if args.surface else defaults_surface.get(name, 8192)
        torch.manual_seed(0)
        for net, result in (("depth", bench_depth(cfg, camera, args, device)),
                            ("occupancy", bench_occupancy(cfg, args, device, proxies, surface)),
                            ("coverage", bench_coverage(cfg, camera, args, device, proxies))):
            rows.append((name, net) + result)
            print(f"  done {name} {net}", file=sys.stderr, flush=True)
    print(f"device={device} threads={args.threads} repeats={args.repeats} torch={torch.__version__}")
    header = ("preset", "network", "params", "infer ms", "fwd+bwd ms", "inference workload",
              "training workload")
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for preset, net, params, infer, train, wi, wt in rows:
        print(f"| {preset} | {net} | {params:,} | {infer:.1f} | {train:.1f} | {wi} | {wt} |")
    print("command: python " + " ".join(sys.argv))


if __name__ == "__main__":
    main()
