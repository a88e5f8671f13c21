"""The model-level check and the coefficient tuner (sb3_uduc.model_check), at smoke size."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from sb3_uduc.dynamics import ProbabilisticEnsemble
from sb3_uduc.model_check import (
    FitSettings,
    LossSetting,
    Transitions,
    ensemble_metrics,
    parse_setting,
    run_check,
)
from sb3_uduc.model_check.check import read_rows
from sb3_uduc.model_check.cli import main as check_main
from sb3_uduc.model_check.data import collect_transitions
from sb3_uduc.model_check.report import summarize
from sb3_uduc.model_check.tune import confirm, screen
from sb3_uduc.model_check.tune_cli import main as tune_main

TINY = FitSettings(ensemble_size=3, hidden=(16, 16), rounds=2, steps_per_round=5)


@pytest.fixture(scope="module")
def cartpole() -> dict[str, Transitions]:
    return {
        "train": collect_transitions("UDUC/CartpoleBalance-v0", 300, 0),
        "nominal": collect_transitions("UDUC/CartpoleBalance-v0", 100, 1),
        "pole_mass=2": collect_transitions("UDUC/CartpoleBalance-v0", 100, 2, pole_mass=2.0),
    }


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("nll", LossSetting("nll")),
        ("uduc:0.01", LossSetting("uduc", 0.01)),
        ("uduc:1:tau=2", LossSetting("uduc", 1.0, uduc_tau=2.0)),
        ("l2:1e-4:reduction=sum", LossSetting("l2", 1e-4, nll_reduction="sum")),
    ],
)
def test_parse_setting_round_trips(text: str, expected: LossSetting) -> None:
    assert parse_setting(text) == expected
    assert parse_setting(expected.key) == expected


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("udcu:1", "valid losses: nll, l2, fdiv, uduc"),
        ("uduc", "needs a coefficient"),
        ("nll:0.1", "no regularizer"),
        ("fdiv:1:tau=2", "UDUC setting"),
        ("uduc:1:temp=2", "unknown option 'temp'"),
        ("uduc:-1", ">= 0"),
        ("l2:1:reduction=max", "valid choices: mean, sum"),
    ],
)
def test_parse_setting_refuses_bad_text_with_the_valid_form(text: str, needle: str) -> None:
    with pytest.raises(ValueError) as err:
        parse_setting(text)
    assert needle in str(err.value)


def test_metrics_relations_hold(cartpole: dict[str, Transitions]) -> None:
    torch.manual_seed(0)
    ens = ProbabilisticEnsemble(4, 1, ensemble_size=4, hidden_sizes=(16,), device="cpu")
    data = cartpole["nominal"]
    obs, act, nxt, rew = (torch.as_tensor(a) for a in data.arrays())
    ens.fit_normalizer(obs, act)
    ens.fit_output_normalizer(ens.targets(obs, nxt, rew))
    m = ensemble_metrics(ens, data)
    assert m["best_member_mse"] <= m["member_mse"]
    assert (
        m["ens_mse"] <= m["member_mse"] + 1e-9
    )  # the mean's error is at most the members' average (convexity)
    assert m["mixture_nll"] <= m["member_nll"] + 1e-9  # Jensen: the mixture's likelihood beats the average
    assert m["disagreement"] > 0 and -1.0 <= m["spearman"] <= 1.0


def test_identical_members_do_not_disagree(cartpole: dict[str, Transitions]) -> None:
    torch.manual_seed(0)
    ens = ProbabilisticEnsemble(4, 1, ensemble_size=3, hidden_sizes=(8,), device="cpu")
    with torch.no_grad():
        for p in ens.ordered_parameters():
            p.copy_(p[:1].expand_as(p))
    m = ensemble_metrics(ens, cartpole["nominal"])
    assert m["disagreement"] == pytest.approx(0.0, abs=1e-6)
    assert m["best_member_mse"] == pytest.approx(m["member_mse"]) == pytest.approx(m["ens_mse"], rel=1e-5)
    assert np.isnan(m["spearman"])


def test_run_check_resumes_without_refitting(cartpole: dict[str, Transitions], tmp_path) -> None:
    sets = {k: v for k, v in cartpole.items() if k != "train"}
    settings = [LossSetting("nll"), LossSetting("uduc", 1.0)]
    new: list[dict] = []
    rows = run_check(
        settings, cartpole["train"], sets, TINY, [0, 1], tmp_path / "rows.jsonl", on_row=new.append
    )
    assert len(rows) == len(new) == 4
    assert {s for r in rows for s in r["sets"]} == {"nominal", "pole_mass=2"}
    again: list[dict] = []
    rows2 = run_check(
        settings, cartpole["train"], sets, TINY, [0, 1, 2], tmp_path / "rows.jsonl", on_row=again.append
    )
    assert [(r["setting"], r["seed"]) for r in again] == [("nll", 2), ("uduc:1", 2)]
    assert len(rows2) == 6
    # the same seed and setting reproduce the same fit
    first = next(r for r in rows if r["setting"] == "nll" and r["seed"] == 0)
    refit = run_check([LossSetting("nll")], cartpole["train"], sets, TINY, [0], tmp_path / "other.jsonl")[0]
    assert refit["sets"] == first["sets"]


def _row(setting: str, seed: int, r2: float, dis: float, best: float) -> dict:
    s = parse_setting(setting)
    sets = {"nominal": {"r2": r2, "disagreement": dis, "best_member_mse": best, "ens_mse": best}}
    for v in (1.0, 2.0):
        sets[f"p={v:g}"] = {
            "r2": 0.0,
            "disagreement": dis * v,
            "best_member_mse": best * v,
            "ens_mse": best * v,
            "param": "p",
            "value": v,
        }
    return {
        "setting": s.key,
        "loss": s.loss,
        "reg_coef": s.reg_coef,
        "uduc_tau": s.uduc_tau,
        "nll_reduction": s.nll_reduction,
        "seed": seed,
        "sets": sets,
    }


def test_screen_applies_the_stated_rule() -> None:
    rows = [
        _row("nll", 0, 0.80, 0.100, 1.00),
        _row("nll", 1, 0.80, 0.102, 1.00),  # seed noise 2 % -> threshold max(5 %, 4 %) = 5 %
        _row("uduc:0.01", 0, 0.80, 0.101, 1.00),
        _row("uduc:0.01", 1, 0.80, 0.103, 1.01),  # inert
        _row("uduc:1", 0, 0.79, 0.150, 0.95),
        _row("uduc:1", 1, 0.79, 0.160, 0.94),  # acts, R^2 within 0.02
        _row("uduc:10", 0, 0.60, 0.400, 0.90),
        _row("uduc:10", 1, 0.61, 0.400, 0.90),  # degrades
        _row("fdiv:1", 0, 0.8, 0.5, 1.0),  # another loss: not in the uduc screen
    ]
    out = {r.setting: r for r in screen(rows, "uduc")}
    assert list(out) == ["uduc:0.01", "uduc:1", "uduc:10"]
    assert [out[k].verdict for k in out] == ["inert", "candidate", "degrades"]
    assert out["uduc:1"].disagreement_ratio == pytest.approx((1.5 + 0.16 / 0.102) / 2)
    assert out["uduc:1"].threshold_disagreement == pytest.approx(0.05)
    noisy = [*rows[:1], _row("nll", 1, 0.8, 0.13, 1.0), *rows[2:]]
    assert screen(noisy, "uduc")[1].threshold_disagreement == pytest.approx(0.6)  # 2 x 30 % seed noise
    with pytest.raises(ValueError, match="baseline"):
        screen(rows[2:], "uduc")


def test_confirm_tries_the_largest_first_stops_at_the_first_accepted_and_resumes(tmp_path) -> None:
    returns = {
        "nll": [500, 700, 900],
        "uduc:10": [100, 150, 200],
        "uduc:1": [520, 650, 930],
        "uduc:0.1": [0, 0, 0],
    }
    calls: list[tuple[str, int]] = []

    def fake(setting, env_id, seed, timesteps, episodes, variant, models):
        calls.append((setting.key, seed))
        return {"setting": setting.key, "seed": seed, "nominal_median": float(returns[setting.key][seed])}

    cands = [LossSetting("uduc", c) for c in (0.1, 10.0, 1.0)]
    results, chosen = confirm(cands, "UDUC/WalkerStand-v0", [0, 1, 2], tmp_path, train_cell=fake)
    assert chosen == LossSetting("uduc", 1.0)
    assert [r.setting for r in results] == ["uduc:10", "uduc:1"]
    assert results[0].accepted is False and results[0].interval[1] < 0
    assert results[1].diffs == [20.0, -50.0, 30.0] and results[1].accepted
    assert ("uduc:0.1", 0) not in calls and calls.count(("nll", 0)) == 1
    calls.clear()
    confirm(cands, "UDUC/WalkerStand-v0", [0, 1, 2], tmp_path, train_cell=fake)
    assert calls == []  # every cell is in rl_cells.jsonl
    with pytest.raises(ValueError, match=">= 2 seeds"):
        confirm(cands, "UDUC/WalkerStand-v0", [0], tmp_path, train_cell=fake)


SMOKE = [
    "--env",
    "cartpole_balance",
    "--random",
    "--seeds",
    "1",
    "--values",
    "2",
    "--train-steps",
    "300",
    "--test-steps",
    "100",
    "--perturbed-steps",
    "100",
    "--rounds",
    "1",
    "--steps-per-round",
    "3",
    "--no-progress",
]


def test_model_check_cli_writes_tables_and_figures_and_resumes(tmp_path, capsys) -> None:
    out = tmp_path / "mc"
    assert check_main([*SMOKE, "--params", "pole_mass", "--settings", "uduc:1", "--out", str(out)]) == 0
    for name in (
        "results.csv",
        "summary.csv",
        "summary.md",
        "screen.md",
        "pole_mass.png",
        "rows.jsonl",
        "data/data.json",
    ):
        assert (out / name).is_file(), name
    rows = read_rows(out / "rows.jsonl")
    assert [r["setting"] for r in rows] == ["nll", "uduc:1"]  # the baseline is added
    assert {r["cpu"] for r in rows} and all("code" in r for r in rows)
    assert "| uduc:1 |" in capsys.readouterr().out
    assert check_main([*SMOKE, "--params", "pole_mass", "--settings", "uduc:1", "--out", str(out)]) == 0
    assert len(read_rows(out / "rows.jsonl")) == 2
    # other data in the same folder is refused
    assert (
        check_main(
            [*SMOKE, "--params", "pole_mass", "--settings", "uduc:1", "--out", str(out), "--data-seed", "5"]
        )
        == 2
    )
    assert "other data" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--settings", "udcu:1"], "valid losses"),
        (["--seeds", "0"], "count of fit seeds"),
        (["--param-values", "pole_mass=-1"], "pole_mass"),
        (["--params", "pole_colour"], "pole_mass"),
    ],
)
def test_model_check_cli_refuses_bad_input_before_writing(tmp_path, capsys, extra, needle) -> None:
    out = tmp_path / "never"
    assert check_main([*SMOKE, "--out", str(out), *extra]) == 2
    assert needle in capsys.readouterr().err
    assert not out.exists()


def test_model_check_refuses_cached_sets_of_a_policy_trained_again_at_the_same_path(tmp_path, capsys) -> None:
    import hashlib
    import json

    from sb3_uduc.envs import get_task
    from sb3_uduc.model_check.cli import build_parser, data_recipe

    zip_path = tmp_path / "policy.zip"
    zip_path.write_bytes(b"the first training's bytes")
    out = tmp_path / "mc"
    argv = [*SMOKE, "--params", "pole_mass", "--out", str(out)]
    argv[argv.index("--random")] = "--model"
    argv.insert(argv.index("--model") + 1, str(zip_path))
    args = build_parser().parse_args(argv)
    recipe = data_recipe(args, get_task(args.env))
    assert recipe["policy_sha256"] == hashlib.sha256(b"the first training's bytes").hexdigest()
    (out / "data").mkdir(parents=True)
    (out / "data" / "data.json").write_text(json.dumps(recipe), encoding="utf-8")
    zip_path.write_bytes(b"another training's bytes")  # same path, another policy
    assert check_main(argv) == 2
    err = capsys.readouterr().err
    assert "other data" in err and "policy_sha256" in err
    assert not (out / "rows.jsonl").exists()


def test_tune_reg_screen_only_writes_its_decision(tmp_path) -> None:
    out = tmp_path / "tune"
    argv = [
        *SMOKE,
        "--params",
        "pole_mass",
        "--out",
        str(out),
        "--loss",
        "fdiv",
        "--grid",
        "0.1",
        "1",
        "--screen-only",
    ]
    assert tune_main(argv) == 0
    record = json.loads((out / "tune-fdiv.json").read_text())
    assert [s["setting"] for s in record["screen"]] == ["fdiv:0.1", "fdiv:1"]
    assert {s["verdict"] for s in record["screen"]} <= {"inert", "candidate", "degrades", "diverged"}
    assert record["rl"] == [] and record["screen_only"]
    assert [s["setting"] for s in summarize(read_rows(out / "rows.jsonl"))] == ["nll", "fdiv:0.1", "fdiv:1"]


def test_confirm_leaves_cells_another_process_runs_and_takes_over_dead_claims(tmp_path) -> None:
    import subprocess
    import sys

    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    try:
        claims = tmp_path / "claims"
        claims.mkdir()
        (claims / "nll-seed0.claim").write_text(str(other.pid))  # a live process runs nll seed 0
        (claims / "uduc_1-seed1.claim").write_text(str(dead.pid))  # a stale claim
        calls: list[tuple[str, int]] = []

        def fake(setting, env_id, seed, timesteps, episodes, variant, models):
            calls.append((setting.key, seed))
            if len(calls) == 3:  # meanwhile the other process finishes its cell
                with (tmp_path / "rl_cells.jsonl").open("a") as f:
                    f.write(json.dumps({"setting": "nll", "seed": 0, "nominal_median": 500.0}) + "\n")
            return {"setting": setting.key, "seed": seed, "nominal_median": 600.0}

        results, chosen = confirm(
            [LossSetting("uduc", 1.0)], "UDUC/WalkerStand-v0", [0, 1], tmp_path, train_cell=fake, poll_s=0.01
        )
    finally:
        other.kill()
    assert ("nll", 0) not in calls and sorted(calls) == [("nll", 1), ("uduc:1", 0), ("uduc:1", 1)]
    assert results[0].baseline_returns == {0: 500.0, 1: 600.0} and chosen == LossSetting("uduc", 1.0)
    assert [p.name for p in (tmp_path / "claims").glob("*.claim")] == ["nll-seed0.claim"]  # ours are released


def test_tune_reg_confirms_the_candidates_with_rl_cells(tmp_path, monkeypatch) -> None:
    from sb3_uduc.model_check import tune

    def fake(setting, env_id, seed, timesteps, episodes, variant, models):
        assert (env_id, timesteps, episodes, variant) == ("UDUC/CartpoleBalance-v0", 77, 3, "cpu")
        return {"setting": setting.key, "seed": seed, "nominal_median": 90.0 + seed}

    monkeypatch.setattr(tune, "_train_cell", fake)
    monkeypatch.setattr(tune, "screen", lambda *a, **k: [_candidate("uduc:2:tau=3", 2.0)])
    out = tmp_path / "tune"
    argv = [*SMOKE, "--params", "pole_mass", "--out", str(out), "--loss", "uduc", "--grid", "2", "--tau", "3",
            "--rl-seeds", "2", "--rl-steps", "77", "--rl-episodes", "3"]  # fmt: skip
    assert tune_main(argv) == 0
    record = json.loads((out / "tune-uduc-tau3.json").read_text())
    assert record["chosen"] == "uduc:2:tau=3" and record["rl"][0]["diffs"] == [0.0, 0.0]
    assert {(r["setting"], r["seed"]) for r in read_rows(out / "rl" / "rl_cells.jsonl")} == {
        ("nll", 0),
        ("nll", 1),
        ("uduc:2:tau=3", 0),
        ("uduc:2:tau=3", 1),
    }


def _candidate(key: str, coef: float):
    from sb3_uduc.model_check.tune import ScreenResult

    return ScreenResult(key, coef, 1.5, 1.0, 0.0, 0.05, 0.05, active=True, degraded=False)


def test_screen_markdown_gives_the_verdicts_and_the_best_member_per_parameter() -> None:
    from sb3_uduc.model_check.report import screen_markdown, screen_verdicts

    rows = [
        _row("nll", 0, 0.80, 0.100, 1.00),
        _row("uduc:1", 0, 0.79, 0.150, 0.95),
        _row("l2:1", 0, 0.1, 0.1, 1.0),
    ]
    verdicts = screen_verdicts(rows)
    assert verdicts == {"uduc:1": "candidate", "l2:1": "degrades"}
    table = screen_markdown(rows, verdicts).splitlines()
    assert table[0].startswith("| setting | verdict | nominal R² | Δ R² | disagreement × | best member × p |")
    assert table[3:5] == [
        "| l2:1 | degrades | 0.100 | -0.700 | 1 | 1 |",
        "| uduc:1 | candidate | 0.790 | -0.010 | 1.5 | 0.95 |",
    ]


def test_a_stochastic_policy_collects_the_same_rows_for_the_same_seed() -> None:
    def policy(obs):
        return torch.rand(1).numpy() * 2 - 1  # draws from torch's global generator, as SB3's predict does

    torch.manual_seed(123)
    expected = torch.rand(1)
    torch.manual_seed(123)
    a = collect_transitions("UDUC/CartpoleBalance-v0", 50, 7, policy)
    assert torch.equal(torch.rand(1), expected)  # the global generator is left as it was
    b = collect_transitions("UDUC/CartpoleBalance-v0", 50, 7, policy)
    c = collect_transitions("UDUC/CartpoleBalance-v0", 50, 8, policy)
    assert all(np.array_equal(x, y) for x, y in zip(a.arrays(), b.arrays(), strict=True))
    assert not np.array_equal(a.actions, c.actions)


COMMITTED = sorted(
    (Path(__file__).resolve().parents[1] / "docs" / "results").glob("model-check-*/rows.jsonl")
)


@pytest.mark.parametrize("rows_path", COMMITTED, ids=lambda p: p.parent.name)
def test_committed_checks_recompute_and_results_md_quotes_them(rows_path: Path, tmp_path) -> None:
    from sb3_uduc.model_check.report import write_report

    folder = rows_path.parent
    write_report(read_rows(rows_path), tmp_path)
    for name in ("summary.csv", "summary.md", "screen.md", "results.csv"):
        assert (tmp_path / name).read_text() == (folder / name).read_text(), f"{folder.name}/{name} differs"
    text = (folder.parents[2] / "RESULTS.md").read_text()
    marker = folder.name.removeprefix("model-check-")
    start = text.index(f"<!-- screen-{marker} -->\n") + len(f"<!-- screen-{marker} -->\n")
    assert text[start : text.index(f"<!-- /screen-{marker} -->")] == (folder / "screen.md").read_text()


@pytest.mark.parametrize(
    "cells",
    sorted(p.parent / "rl" / "rl_cells.jsonl" for p in COMMITTED if (p.parent / "rl").is_dir()),
    ids=lambda p: p.parents[1].name,
)
def test_results_md_quotes_the_committed_rl_cells(cells: Path) -> None:
    from sb3_uduc.model_check.tune import rl_markdown

    text = (cells.parents[4] / "RESULTS.md").read_text()
    marker = cells.parents[1].name.removeprefix("model-check-")
    start = text.index(f"<!-- rl-{marker} -->\n") + len(f"<!-- rl-{marker} -->\n")
    assert text[start : text.index(f"<!-- /rl-{marker} -->")] == rl_markdown(cells)
    assert {r["timesteps"] for r in read_rows(cells)} == {20_000}


def _tiny_learner(loss: str, coef: float, path: Path) -> Path:
    from sb3_uduc import SACWithModel

    model = SACWithModel(
        "UDUC/CartpoleBalance-v0",
        zoo_variant=None,
        seed=0,
        model_loss=loss,
        reg_coef=coef,
        learning_starts=50,
        model_train_freq=50,
        rollouts_per_step=5,
        model_max_steps=5,
        ensemble_size=3,
        model_hidden=[16],
        epoch_length=100,
        policy_kwargs={"net_arch": [16]},
    )
    model.learn(120)
    model.save(path)
    return path


def test_model_check_trained_scores_saved_ensembles_in_one_unit(cartpole, tmp_path, capsys) -> None:
    """``--trained`` scores each zip's own ensemble (no fit), pairs it with nll's of the same seed, and skips
    a zip it has scored; with the ensemble's own normalizer as the unit the figures are the default ones."""
    from sb3_uduc.model_check.metrics import ensemble_metrics
    from sb3_uduc.model_check.trained import common_scale

    zips = [_tiny_learner("nll", 0.0, tmp_path / "a.zip"), _tiny_learner("uduc", 0.5, tmp_path / "b.zip")]
    out = tmp_path / "mc"
    args = ["--env", "cartpole_balance", "--random", "--params", "pole_mass", "--values", "2"]
    args += ["--test-steps", "100", "--perturbed-steps", "100", "--no-progress", "--out", str(out)]
    assert check_main([*args, "--trained", *map(str, zips)]) == 0
    rows = read_rows(out / "trained" / "rows.jsonl")
    assert [(r["setting"], r["seed"]) for r in rows] == [("nll", 0), ("uduc:0.5", 0)]
    assert not (out / "data" / "train.npz").exists()  # no fit, no training rows
    assert "| uduc:0.5 |" in capsys.readouterr().out
    assert (out / "trained" / "pole_mass.png").is_file()
    assert check_main([*args, "--trained", *map(str, zips)]) == 0
    assert len(read_rows(out / "trained" / "rows.jsonl")) == 2
    assert check_main([*args, "--trained", str(tmp_path / "missing.zip")]) == 2
    assert "no such file" in capsys.readouterr().err
    from sb3_uduc import SACWithModel

    ens = SACWithModel.load(zips[1]).ensemble
    own = (ens.output_mean, ens.output_std)
    assert ensemble_metrics(ens, cartpole["nominal"], scale=own) == pytest.approx(
        ensemble_metrics(ens, cartpole["nominal"]), rel=1e-5, abs=1e-6
    )
    mean, std = common_scale(cartpole["nominal"])
    assert mean.shape == std.shape == (ens.out_dim,) and bool((std > 0).all())
