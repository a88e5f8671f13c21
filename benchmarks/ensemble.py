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

Timings are interleaved over several rounds and the best round is reported (the development machine is shared,
so the median is printed too). Usage::

    python benchmarks/ensemble.py [--threads N] [--rounds 5] [--seconds 0.6] [--out results/benchmarks/ensemble.json]
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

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
def _time_calls(fn: Callable[[], object], seconds: float) -> float:
    """Seconds per call of ``fn`` over about ``seconds`` of wall time."""
    n, start = 0, time.perf_counter()
    while True:
        fn()
        n += 1
        elapsed = time.perf_counter() - start
        if elapsed >= seconds and n >= 3:
            return elapsed / n


def _interleaved(fns: dict[str, Callable[[], object]], rounds: int, seconds: float) -> dict[str, list[float]]:
    for fn in fns.values():  # warm-up
        for _ in range(3):
            fn()
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(rounds):
        for name, fn in fns.items():
            times[name].append(_time_calls(fn, seconds))
    return times


def _matmul_flops(in_dim: int, out_dim: int, n_members: int, rows: int) -> tuple[float, float]:
    """(forward, train-step) matmul FLOPs: fwd 2NP; backward adds 2NP (weight grads) + 2N(P - P_first)."""
    sizes = [in_dim, *HIDDEN, 2 * out_dim]
    per_layer = [a * b for a, b in itertools.pairwise(sizes)]
    fwd = 2.0 * rows * n_members * sum(per_layer)
    train = fwd + 2.0 * rows * n_members * sum(per_layer) + 2.0 * rows * n_members * sum(per_layer[1:])
    return fwd, train


def _mm_rate(rounds: int, seconds: float, size: int = 2048) -> float:
    a, b = torch.randn(size, size), torch.randn(size, size)
    times = _interleaved({"mm": lambda: torch.mm(a, b)}, rounds, seconds)["mm"]
    return 2.0 * size**3 / min(times)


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
    w = torch.ones(trainer.ensemble.ensemble_size, x.shape[-2])

    def step() -> None:
        trainer._step(x, y, w)

    return step


# ---------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's default)")
    parser.add_argument("--rounds", type=int, default=5, help="interleaved timing rounds (best is reported)")
    parser.add_argument("--seconds", type=float, default=0.6, help="seconds per timing window")
    parser.add_argument("--out", type=Path, default=Path("results/benchmarks/ensemble.json"))
    args = parser.parse_args(argv)
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    load_start = os.getloadavg()
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads, {os.cpu_count()} CPUs, load {load_start}"
    )

    mm = _mm_rate(args.rounds, args.seconds)
    print(f"large torch.mm (2048^3): {mm / 1e9:.1f} GFLOP/s")
    results: dict[str, object] = {"threads": torch.get_num_threads(), "mm_gflops": mm / 1e9, "cases": {}}
    rows_md = []
    for n_members, (obs_dim, act_dim) in CASES.items():
        in_dim, out_dim = obs_dim + act_dim, obs_dim + 1
        x = torch.randn(n_members, BATCH, in_dim)
        y = torch.randn(n_members, BATCH, out_dim)
        ours = ProbabilisticEnsemble(obs_dim, act_dim, n_members, HIDDEN, device="cpu")
        loop = LoopEnsemble(in_dim, out_dim, n_members)
        mbrl = MbrlStyleEnsemble(in_dim, out_dim, n_members)
        # Same optimizer for the three layer implementations: torch's default Adam.
        # The three layer implementations get the same optimizer: torch's default Adam (a per-tensor loop on
        # CPU, as a user would write it) and the fused Adam kernel (what EnsembleTrainer uses).
        fns = {}
        for name, model in (("ours", ours), ("loop", loop), ("mbrl", mbrl)):
            fns[name] = _nll_step(model, torch.optim.Adam(model.parameters(), lr=3e-4), x, y)
            fused = torch.optim.Adam(model.parameters(), lr=3e-4, fused=True)
            fns[name + "_fused"] = _nll_step(model, fused, x, y)
        # Full trainer steps (fused Adam, finite checks, grad norm, per-step Polyak), shared rows (the default).
        xs, ys = x[0], y[0]
        for loss in ("nll", "uduc", "l2", "fdiv"):
            ens = ProbabilisticEnsemble(obs_dim, act_dim, n_members, HIDDEN, device="cpu")
            reg = None if loss == "nll" else 1e-2
            fns[f"trainer_{loss}"] = _trainer_step(
                EnsembleTrainer(ens, loss=loss, reg_coef=reg, seed=0), xs, ys
            )
        ens_r = ProbabilisticEnsemble(obs_dim, act_dim, n_members, HIDDEN, device="cpu")
        trainer_r = EnsembleTrainer(ens_r, loss="uduc", bootstrap="resample", seed=0)
        fns["trainer_uduc_resample"] = _trainer_step(trainer_r, x, y)
        times = _interleaved(fns, args.rounds, args.seconds)
        best = {k: min(v) for k, v in times.items()}
        median = {k: statistics.median(v) for k, v in times.items()}

        def paired(slow: str, fast: str, t: dict[str, list[float]] = times) -> float:
            """Median over rounds of t[slow] / t[fast], timed back to back (robust to load changes)."""
            return statistics.median(a / b for a, b in zip(t[slow], t[fast], strict=True))

        ratios = {
            "loop/ours": paired("loop", "ours"),
            "mbrl/ours": paired("mbrl", "ours"),
            "loop_fused/ours_fused": paired("loop_fused", "ours_fused"),
            "mbrl_fused/ours_fused": paired("mbrl_fused", "ours_fused"),
            "trainer_uduc/trainer_nll": paired("trainer_uduc", "trainer_nll"),
        }
        _, train_flops = _matmul_flops(in_dim, out_dim, n_members, BATCH)

        # Prediction of 100k rows: grouped (one member per row) vs all members.
        n_rows = 100_000
        obs, act = torch.randn(n_rows, obs_dim), torch.randn(n_rows, act_dim)
        gen = torch.Generator().manual_seed(0)
        pred = _interleaved(
            {
                "grouped": lambda o=obs, a=act, e=ours, g=gen: e.predict(o, a, generator=g),
                "all_members": lambda o=obs, a=act, e=ours: e.members_distribution(o, a),
            },
            max(2, args.rounds // 2),
            args.seconds,
        )
        fwd_flops_grouped, _ = _matmul_flops(in_dim, out_dim, 1, n_rows)
        case = {
            "obs_dim": obs_dim,
            "act_dim": act_dim,
            "best_s": best,
            "median_s": median,
            "steps_per_s": {k: 1.0 / v for k, v in best.items()},
            "paired_time_ratios": ratios,
            "gflops": {k: train_flops / best[k] / 1e9 for k in fns if not k.startswith("trainer")},
            "predict_100k_s": {k: min(v) for k, v in pred.items()},
            "predict_grouped_gflops": fwd_flops_grouped / min(pred["grouped"]) / 1e9,
        }
        results["cases"][str(n_members)] = case  # type: ignore[index]
        ratio = ratios["trainer_uduc/trainer_nll"]
        fr = {k: case["gflops"][k] / (mm / 1e9) for k in ("ours", "ours_fused")}  # type: ignore[index]
        rows_md.append(
            f"| {n_members} ({obs_dim}+{act_dim}) | "
            f"{1 / best['ours']:.1f} / {1 / best['loop']:.1f} / {1 / best['mbrl']:.1f} | "
            f"{ratios['loop/ours']:.2f}x / {ratios['mbrl/ours']:.2f}x | "
            f"{1 / best['ours_fused']:.1f} / {1 / best['loop_fused']:.1f} / {1 / best['mbrl_fused']:.1f} | "
            f"{ratios['loop_fused/ours_fused']:.2f}x / {ratios['mbrl_fused/ours_fused']:.2f}x | "
            f"{case['gflops']['ours']:.0f} ({fr['ours']:.0%}) / {case['gflops']['ours_fused']:.0f} "
            f"({fr['ours_fused']:.0%}) | {1 / best['trainer_nll']:.1f} / {1 / best['trainer_uduc']:.1f} | "
            f"{ratio:.2f} | {min(pred['grouped']) * 1e3:.0f} / {min(pred['all_members']) * 1e3:.0f} |"
        )
        print(f"B={n_members}: best s/step " + ", ".join(f"{k} {v * 1e3:.1f} ms" for k, v in best.items()))
        print(
            f"B={n_members}: median s/step " + ", ".join(f"{k} {v * 1e3:.1f} ms" for k, v in median.items())
        )
        print(
            f"B={n_members}: predict 100k rows grouped {min(pred['grouped']) * 1e3:.0f} ms, "
            f"all members {min(pred['all_members']) * 1e3:.0f} ms"
        )
    load_end = os.getloadavg()
    results["load_avg_start"], results["load_avg_end"] = load_start, load_end
    print()
    print(
        f"threads {torch.get_num_threads()}; large mm {mm / 1e9:.1f} GFLOP/s; load average {load_start[0]:.1f} -> "
        f"{load_end[0]:.1f}; steps/s and GFLOP/s: best of {args.rounds} interleaved rounds; ratios: median over "
        "rounds of back-to-back time ratios"
    )
    print(
        "| B (obs+act) | steps/s ours / loop / mbrl-style (default Adam) | ours vs loop / vs mbrl-style | "
        "steps/s ours / loop / mbrl-style (fused Adam) | ours vs loop / vs mbrl-style | "
        "ours GFLOP/s (of mm): default / fused Adam | trainer steps/s NLL / UDUC | UDUC/NLL time | "
        "predict 100k rows ms: grouped / all B |"
    )
    print("|" + "---|" * 9)
    for row in rows_md:
        print(row)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2))
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
