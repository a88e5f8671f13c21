"""Benchmark of the vectorized probabilistic ensemble (issue 3).

Prints, in one run:

- train steps/s (NLL, Adam, batch 256 per member, 4 x 200 SiLU) for B = 5 (walker dims) and B = 7 (humanoid
  dims) for (i) our ``ProbabilisticEnsemble``, (ii) a per-member loop of ``nn.Linear`` stacks, (iii) a
  straightforward batched-matmul layer written the way mbrl-lib writes it (``x.matmul(W) + b``; re-implemented
  here), all three with the same optimizer (torch's default Adam, and the fused Adam the trainer uses);
- the achieved matmul FLOP/s of each as a fraction of a large ``torch.mm`` measured in the same run;
- the full trainer step (finite checks, grad norm, Polyak target update) for the NLL and UDUC losses and their
  time ratio;
- ``predict`` time for 100k rows (one random member per row, grouped) vs computing all B members.

Timing: the development machine is a shared 2-vCPU VM whose speed drifts by up to 2x within seconds (the large
mm alone ranged 144-299 GFLOP/s within one minute). So every implementation, and the large mm, is called once per
iteration (in a shuffled order), for ``--iters`` iterations, and each call is timed on its own: drifts hit all of them alike.
Reported per implementation: the median call time (and the 10th percentile, "p10"); ratios and FLOP/s fractions
are medians over iterations of the ratio within the iteration. Usage::

    python benchmarks/ensemble.py [--threads N] [--iters 150] [--malloc tuned|default] [--device cpu|cuda]
        [--out FILE.json]

On ``--device cuda`` every call is timed between two ``torch.cuda.synchronize()`` calls.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import random
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from sb3_uduc.allocator import tune_malloc
from sb3_uduc.dynamics import EnsembleTrainer, ProbabilisticEnsemble, gaussian_nll

HIDDEN = (200, 200, 200, 200)
BATCH = 256
CASES = {5: (24, 6), 7: (67, 21)}  # B -> (obs_dim, act_dim): walker (B = 5) and humanoid (B = 7), Table 4


# ---------------------------------------------------------------------- (ii) and (iii): reference models
class LoopEnsemble(nn.Module):
    """(ii) B independent ``nn.Linear`` stacks evaluated one after the other."""

    def __init__(self, in_dim: int, out_dim: int, n_members: int) -> None:
        super().__init__()
        sizes = [in_dim, *HIDDEN, 2 * out_dim]
        self.members = nn.ModuleList()
        for _ in range(n_members):
            layers: list[nn.Module] = []
            for i, (a, b) in enumerate(itertools.pairwise(sizes)):
                layers.append(nn.Linear(a, b))
                if i < len(sizes) - 2:
                    layers.append(nn.SiLU())
            self.members.append(nn.Sequential(*layers))
        self.max_logvar = nn.Parameter(torch.full((n_members, 1, out_dim), 0.5))
        self.min_logvar = nn.Parameter(torch.full((n_members, 1, out_dim), -10.0))
        self.out_dim = out_dim

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = torch.stack([m(x[b]) for b, m in enumerate(self.members)])
        mean, raw = out.split(self.out_dim, dim=-1)
        logvar = self.max_logvar - F.softplus(self.max_logvar - raw)
        return mean, self.min_logvar + F.softplus(logvar - self.min_logvar)


class MbrlStyleLinear(nn.Module):
    """(iii) An ensemble linear layer as mbrl-lib writes it: ``x.matmul(weight) + bias``."""

    def __init__(self, n_members: int, in_size: int, out_size: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.randn(n_members, in_size, out_size) / in_size**0.5)
        self.bias = nn.Parameter(torch.zeros(n_members, 1, out_size))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x.matmul(self.weight) + self.bias


class MbrlStyleEnsemble(nn.Module):
    def __init__(self, in_dim: int, out_dim: int, n_members: int) -> None:
        super().__init__()
        sizes = [in_dim, *HIDDEN]
        self.hidden = nn.Sequential(
            *[m for a, b in itertools.pairwise(sizes) for m in (MbrlStyleLinear(n_members, a, b), nn.SiLU())]
        )
        self.head = MbrlStyleLinear(n_members, HIDDEN[-1], 2 * out_dim)
        self.max_logvar = nn.Parameter(torch.full((n_members, 1, out_dim), 0.5))
        self.min_logvar = nn.Parameter(torch.full((n_members, 1, out_dim), -10.0))
        self.out_dim = out_dim

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, raw = self.head(self.hidden(x)).split(self.out_dim, dim=-1)
        logvar = self.max_logvar - F.softplus(self.max_logvar - raw)
        return mean, self.min_logvar + F.softplus(logvar - self.min_logvar)


# ---------------------------------------------------------------------- timing helpers
def _sync(device: str) -> None:
    """Wait for the device's queued kernels (CUDA runs them asynchronously; a no-op on the CPU)."""
    if torch.device(device).type == "cuda":
        torch.cuda.synchronize(device)


def _alternating(
    fns: dict[str, Callable[[], object]], iters: int, warmup: int = 5, device: str = "cpu"
) -> dict[str, list[float]]:
    """Seconds per call of every ``fn``: each iteration calls every ``fn`` once (shuffled order), timing each."""
    for fn in fns.values():
        for _ in range(warmup):
            fn()
    _sync(device)
    times: dict[str, list[float]] = {k: [] for k in fns}
    order = list(fns)
    shuffler = random.Random(0)
    for _ in range(iters):
        # A fresh order every iteration: whichever call follows the large mm finds cold caches, and no
        # implementation should always be that one.
        shuffler.shuffle(order)
        for name in order:
            start = time.perf_counter()
            fns[name]()
            _sync(device)
            times[name].append(time.perf_counter() - start)
    return times


def _p10(values: list[float]) -> float:
    return sorted(values)[len(values) // 10]


def _matmul_flops(in_dim: int, out_dim: int, n_members: int, rows: int) -> tuple[float, float]:
    """(forward, train-step) matmul FLOPs: fwd 2NP; backward adds 2NP (weight grads) + 2N(P - P_first)."""
    sizes = [in_dim, *HIDDEN, 2 * out_dim]
    per_layer = [a * b for a, b in itertools.pairwise(sizes)]
    fwd = 2.0 * rows * n_members * sum(per_layer)
    train = fwd + 2.0 * rows * n_members * sum(per_layer) + 2.0 * rows * n_members * sum(per_layer[1:])
    return fwd, train


MM_SIZE = 2048


def _mm_call(size: int = MM_SIZE, device: str = "cpu") -> Callable[[], object]:
    a, b = torch.randn(size, size, device=device), torch.randn(size, size, device=device)
    return lambda: torch.mm(a, b)


def _nll_step(
    model: nn.Module, optimizer: torch.optim.Optimizer, x: torch.Tensor, y: torch.Tensor
) -> Callable[[], None]:
    def step() -> None:
        mean, logvar = model(x)
        loss = gaussian_nll(mean, logvar, y).mean(dim=1).sum()
        loss = loss + 0.01 * (model.max_logvar - model.min_logvar).sum()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    return step


def _trainer_step(trainer: EnsembleTrainer, x: torch.Tensor, y: torch.Tensor) -> Callable[[], None]:
    w = torch.ones(trainer.ensemble.ensemble_size, x.shape[-2], device=x.device)

    def step() -> None:
        trainer._step(x, y, w)

    return step


# ---------------------------------------------------------------------- main
def _matmul_chain(model: ProbabilisticEnsemble, x: torch.Tensor) -> Callable[[], None]:
    """The step's GEMMs alone (same shapes, forward and backward; no bias, SiLU, loss or optimizer)."""
    weights = [w.detach().clone().requires_grad_() for w in model.weights]

    def step() -> None:
        h = x
        for w in weights:
            h = torch.bmm(h, w)
        for w in weights:
            w.grad = None
        h.sum().backward()

    return step


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's default)")
    parser.add_argument("--iters", type=int, default=150, help="iterations (every implementation once each)")
    parser.add_argument(
        "--malloc",
        choices=("tuned", "default"),
        default="tuned",
        help="tuned: sb3_uduc.tune_malloc() first, as the sb3-uduc command-line tools do; default: glibc's own",
    )
    parser.add_argument("--device", default="cpu", help="torch device, e.g. cpu or cuda (default: cpu)")
    parser.add_argument("--out", type=Path, default=Path("results/benchmarks/ensemble.json"))
    args = parser.parse_args(argv)
    device = args.device
    if torch.device(device).type == "cuda" and not torch.cuda.is_available():
        parser.error(f"--device {device}: torch {torch.__version__} sees no CUDA device; valid here: cpu")
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    if args.malloc == "tuned" and not tune_malloc():
        print("note: not glibc, malloc left as it is")
    torch.manual_seed(0)
    load_start = os.getloadavg()
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads, {os.cpu_count()} CPUs, "
        f"malloc {args.malloc}, load {load_start}, device {device}"
        + (f" ({torch.cuda.get_device_name(device)})" if torch.device(device).type == "cuda" else "")
    )
    mm_flops = 2.0 * MM_SIZE**3
    results: dict[str, object] = {
        "threads": torch.get_num_threads(),
        "device": device,
        "device_name": torch.cuda.get_device_name(device) if torch.device(device).type == "cuda" else "cpu",
        "iters": args.iters,
        "malloc": args.malloc,
        "cases": {},
    }
    rows_md = []
    for n_members, (obs_dim, act_dim) in CASES.items():
        in_dim, out_dim = obs_dim + act_dim, obs_dim + 1
        x = torch.randn(n_members, BATCH, in_dim, device=device)
        y = torch.randn(n_members, BATCH, out_dim, device=device)
        ours = ProbabilisticEnsemble(obs_dim, act_dim, n_members, HIDDEN, device=device)
        loop = LoopEnsemble(in_dim, out_dim, n_members).to(device)
        mbrl = MbrlStyleEnsemble(in_dim, out_dim, n_members).to(device)
        # The three layer implementations get the same optimizer: torch's default Adam (a per-tensor loop on
        # CPU, as a user would write it) and the fused Adam kernel (what EnsembleTrainer uses).
        fns: dict[str, Callable[[], object]] = {"mm": _mm_call(device=device)}
        for name, model in (("ours", ours), ("loop", loop), ("mbrl", mbrl)):
            fns[name] = _nll_step(model, torch.optim.Adam(model.parameters(), lr=3e-4), x, y)
            fused = torch.optim.Adam(model.parameters(), lr=3e-4, fused=True)
            fns[name + "_fused"] = _nll_step(model, fused, x, y)
        fns["matmuls_only"] = _matmul_chain(ours, x)
        # Full trainer steps (fused Adam, finite checks, grad norm, per-step Polyak), shared rows (the default).
        xs, ys = x[0], y[0]
        for loss in ("nll", "uduc", "l2", "fdiv"):
            ens = ProbabilisticEnsemble(obs_dim, act_dim, n_members, HIDDEN, device=device)
            reg = None if loss == "nll" else 1e-2
            fns[f"trainer_{loss}"] = _trainer_step(
                EnsembleTrainer(ens, loss=loss, reg_coef=reg, seed=0), xs, ys
            )
        ens_r = ProbabilisticEnsemble(obs_dim, act_dim, n_members, HIDDEN, device=device)
        trainer_r = EnsembleTrainer(ens_r, loss="uduc", bootstrap="resample", seed=0)
        fns["trainer_uduc_resample"] = _trainer_step(trainer_r, x, y)
        times = _alternating(fns, args.iters, device=device)
        median = {k: statistics.median(v) for k, v in times.items()}
        p10 = {k: _p10(v) for k, v in times.items()}

        def paired(slow: str, fast: str, t: dict[str, list[float]] = times) -> float:
            """Median over iterations of t[slow] / t[fast] (calls of the same iteration, back to back)."""
            return statistics.median(a / b for a, b in zip(t[slow], t[fast], strict=True))

        ratios = {
            "loop/ours": paired("loop", "ours"),
            "mbrl/ours": paired("mbrl", "ours"),
            "loop_fused/ours_fused": paired("loop_fused", "ours_fused"),
            "mbrl_fused/ours_fused": paired("mbrl_fused", "ours_fused"),
            "trainer_uduc/trainer_nll": paired("trainer_uduc", "trainer_nll"),
            "trainer_l2/trainer_nll": paired("trainer_l2", "trainer_nll"),
            "trainer_fdiv/trainer_nll": paired("trainer_fdiv", "trainer_nll"),
            "trainer_uduc_resample/trainer_nll": paired("trainer_uduc_resample", "trainer_nll"),
        }
        _, train_flops = _matmul_flops(in_dim, out_dim, n_members, BATCH)
        # Fraction of the large mm's rate: per iteration (step FLOP/s) / (mm FLOP/s), median over iterations.
        of_mm = {
            k: statistics.median(
                (train_flops / t) / (mm_flops / m) for t, m in zip(times[k], times["mm"], strict=True)
            )
            for k in ("ours", "ours_fused", "loop", "loop_fused", "mbrl", "mbrl_fused", "matmuls_only")
        }

        # Prediction of 100k rows: grouped (one member per row) vs all members.
        n_rows = 100_000
        obs, act = torch.randn(n_rows, obs_dim, device=device), torch.randn(n_rows, act_dim, device=device)
        gen = torch.Generator(device).manual_seed(0)
        pred = _alternating(
            {
                "grouped": lambda o=obs, a=act, e=ours, g=gen: e.predict(o, a, generator=g),
                "all_members": lambda o=obs, a=act, e=ours: e.members_distribution(o, a),
            },
            max(5, args.iters // 10),
            warmup=2,
            device=device,
        )
        case = {
            "obs_dim": obs_dim,
            "act_dim": act_dim,
            "median_s": median,
            "p10_s": p10,
            "steps_per_s_median": {k: 1.0 / v for k, v in median.items()},
            "paired_time_ratios": ratios,
            "mm_gflops_median": mm_flops / median["mm"] / 1e9,
            "gflops_median": {k: train_flops / median[k] / 1e9 for k in of_mm},
            "fraction_of_mm": of_mm,
            "predict_100k_s_median": {k: statistics.median(v) for k, v in pred.items()},
        }
        results["cases"][str(n_members)] = case  # type: ignore[index]
        sps = {k: 1.0 / v for k, v in median.items()}
        gf = case["gflops_median"]
        rows_md.append(
            f"| {n_members} ({obs_dim}+{act_dim}) | "
            f"{sps['ours']:.1f} / {sps['loop']:.1f} / {sps['mbrl']:.1f} | "
            f"{ratios['loop/ours']:.2f}x / {ratios['mbrl/ours']:.2f}x | "
            f"{sps['ours_fused']:.1f} / {sps['loop_fused']:.1f} / {sps['mbrl_fused']:.1f} | "
            f"{ratios['loop_fused/ours_fused']:.2f}x / {ratios['mbrl_fused/ours_fused']:.2f}x | "
            f"{case['mm_gflops_median']:.0f} | {gf['ours']:.0f} ({of_mm['ours']:.0%}) / "  # type: ignore[index]
            f"{gf['ours_fused']:.0f} ({of_mm['ours_fused']:.0%}) | "  # type: ignore[index]
            f"{gf['matmuls_only']:.0f} ({of_mm['matmuls_only']:.0%}) | "  # type: ignore[index]
            f"{sps['trainer_nll']:.1f} / {sps['trainer_uduc']:.1f} | "
            f"{ratios['trainer_uduc/trainer_nll']:.2f} | "
            f"{case['predict_100k_s_median']['grouped'] * 1e3:.0f} / "  # type: ignore[index]
            f"{case['predict_100k_s_median']['all_members'] * 1e3:.0f} |"  # type: ignore[index]
        )
        print(f"B={n_members}: median ms/call " + ", ".join(f"{k} {v * 1e3:.2f}" for k, v in median.items()))
        print(f"B={n_members}: p10 ms/call " + ", ".join(f"{k} {v * 1e3:.2f}" for k, v in p10.items()))
        print(f"B={n_members}: paired ratios " + ", ".join(f"{k} {v:.2f}" for k, v in ratios.items()))
    load_end = os.getloadavg()
    results["load_avg_start"], results["load_avg_end"] = load_start, load_end
    print()
    print(
        f"threads {torch.get_num_threads()}; malloc {args.malloc}; load average {load_start[0]:.1f} -> {load_end[0]:.1f}; "
        f"{args.iters} iterations, every implementation called once per iteration; steps/s and GFLOP/s from median "
        "call times; ratios and fractions of the mm: medians over iterations of within-iteration ratios"
    )
    print(
        "| B (obs+act) | steps/s ours / loop / mbrl-style (default Adam) | ours vs loop / vs mbrl-style | "
        "steps/s ours / loop / mbrl-style (fused Adam) | ours vs loop / vs mbrl-style | "
        f"{MM_SIZE}^3 mm GFLOP/s | ours GFLOP/s (of mm): default / fused Adam | its GEMMs alone (of mm) | "
        "trainer steps/s NLL / UDUC | UDUC/NLL time | predict 100k rows ms: grouped / all B |"
    )
    print("|" + "---|" * 11)
    for row in rows_md:
        print(row)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2))
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
