"""Domain randomization: RandomizedEnv / ``make_env(..., randomize=...)``.

The physics changes between episodes, equals (array for array, and first observation) a fixed-value env
with the drawn values, seeding reproduces the draws, log-uniform draws are log-uniform, bad specs raise one
clear error before MuJoCo is touched, the env checkers pass and the patch cache stays bounded.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import sb3_uduc  # noqa: F401  (registers the UDUC IDs)
from sb3_uduc.envs import EnvSpecError, OutOfTestRangeWarning, RandomizedEnv, make_env, parse_env_id
from sb3_uduc.envs.randomized.model_patching import model_arrays, model_structs
from sb3_uduc.envs.randomized.patch_cache import ModelPatchCache
from sb3_uduc.envs.randomized.ranges import DEFAULT_RESOLUTION, RandomRange

WALKER_DR = {"thigh_length": (0.15, 0.4), "joint_damping": (1.0, 10.0, "log"), "friction": (0.3, 1.5)}


def _raw(env):
    return env.unwrapped.physics.model.ptr


def _assert_same_model(a, b) -> None:
    arrays_a, arrays_b = model_arrays(a), model_arrays(b)
    assert arrays_a.keys() == arrays_b.keys()
    bad = [n for n in arrays_a if not np.array_equal(arrays_a[n], arrays_b[n])]
    assert not bad, f"model arrays differ: {bad}"
    structs_a, structs_b = model_structs(a), model_structs(b)
    bad = [n for n in structs_a if not np.array_equal(structs_a[n], structs_b[n])]
    assert not bad, f"model opt/stat differ: {bad}"


def _rollout(env, seed, actions):
    obs, info = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        out.append(env.step(a)[0])
    return np.stack(out), info


# ------------------------------------------------------------------------------- physics is swapped exactly


@pytest.mark.parametrize(
    ("env_id", "randomize"),
    [
        ("UDUC/WalkerStand-v0", WALKER_DR),
        ("UDUC/WalkerWalk-friction1.2-v0", {"torso": (0.2, 0.6), "thigh": (0.1, 0.3)}),
        ("UDUC/HumanoidWalk-v0", {"head_size": (0.05, 0.15), "damping": (0.05, 1.2), "friction": (0.5, 2.0)}),
    ],
)
def test_physics_changes_and_equals_fixed_env(env_id, randomize):
    env = make_env(env_id, randomize=randomize)
    assert isinstance(env, RandomizedEnv)
    spec, fixed = parse_env_id(env_id)
    nominal = make_env(env_id)
    assert env.observation_space == nominal.observation_space
    assert env.action_space == nominal.action_space
    assert env.observation_groups == nominal.unwrapped.observation_groups
    actions = np.random.default_rng(0).uniform(-1, 1, size=(5, spec.act_dim)).astype(np.float32)
    seen = []
    for seed in (1, 2, 3):
        traj, info = _rollout(env, seed, actions)
        params = info["params"]
        assert list(params) == list(spec.params)  # every parameter, canonical order
        assert params == env.params and {k: params[k] for k in env.ranges} == env.drawn_params
        for name, value in fixed.items():
            assert params[name] == value
        for name, r in env.ranges.items():
            assert r.lo <= params[name] <= r.hi
        assert env.unwrapped.params == params
        # a fixed-value env with the drawn values: same compiled model, same trajectory, bit for bit
        ref = make_env(spec.base_id, **params)
        _assert_same_model(_raw(env), _raw(ref))
        ref_traj, _ = _rollout(ref, seed, actions)
        np.testing.assert_array_equal(traj, ref_traj)
        ref.close()
        seen.append(
            {
                f: np.array(getattr(_raw(env), f))
                for f in ("dof_damping", "geom_size", "geom_pos", "geom_friction")
            }
        )
    # the physics actually changed between episodes, in the fields of the randomized parameters
    named = env.unwrapped.physics.named.model
    changed = {f for f in seen[0] if not np.array_equal(seen[0][f], seen[1][f])}
    if "joint_damping" in env.ranges:
        assert "dof_damping" in changed
    if "contact_friction" in env.ranges:
        assert "geom_friction" in changed
    if {"thigh_length", "torso_length", "head_size"} & set(env.ranges):
        assert "geom_size" in changed
    if "thigh_length" in env.ranges:
        assert named.geom_size["right_thigh", 1] == env.params["thigh_length"]
        assert named.geom_pos["left_thigh", 2] == -env.params["thigh_length"]
    env.close()
    nominal.close()


def test_cartpole_params_change_and_equal_fixed_env():
    env = make_env(
        "UDUC/CartpoleBalance-v0", randomize={"mass": (0.05, 10.0, "log"), "pole_length": (0.3, 3.0)}
    )
    actions = np.random.default_rng(0).uniform(-1, 1, size=(20, 1)).astype(np.float32)
    drawn = []
    for seed in (4, 5):
        traj, info = _rollout(env, seed, actions)
        assert env.unwrapped.params == info["params"]
        ref = make_env("UDUC/CartpoleBalance-v0", **info["params"])
        ref_traj, _ = _rollout(ref, seed, actions)
        np.testing.assert_array_equal(traj, ref_traj)
        drawn.append(info["params"])
    assert (
        drawn[0]["pole_mass"] != drawn[1]["pole_mass"] and drawn[0]["pole_length"] != drawn[1]["pole_length"]
    )
    with pytest.raises(AttributeError):
        _ = env.observation_groups  # cart-pole has none


def test_nominal_draw_restores_stock_values():
    # humanoid nominal friction 1.0 is "max(0.7, 1.0)": the stock model has 0.7 on the body geoms and 1 on
    # the floor; a draw of exactly the nominal value must give the stock model, not 1.0 everywhere
    env = make_env("UDUC/HumanoidWalk-v0", randomize={"friction": (1.0, 1.0), "damping": (0.2, 0.2)})
    stock = make_env("UDUC/HumanoidWalk-v0")
    env.reset(seed=0)
    _assert_same_model(_raw(env), _raw(stock))
    env.close()
    stock.close()


def test_unseeded_resets_continue_and_walker_stays_exact():
    env = make_env("UDUC/WalkerStand-v0", randomize={"torso": (0.15, 0.5), "damping": (0.1, 5.0)})
    env.reset(seed=11)
    for _ in range(3):
        _, info = env.reset()
        ref = make_env("UDUC/WalkerStand-v0", **info["params"])
        _assert_same_model(_raw(env), _raw(ref))
        ref.close()
    env.close()


# ------------------------------------------------------------------------------- seeding & distributions


def test_seed_reproduces_sequence_of_draws():
    def draws(env, seed, n=6):
        out = [env.reset(seed=seed)[1]["params"]]
        out += [env.reset()[1]["params"] for _ in range(n - 1)]
        return out

    env = make_env("UDUC/WalkerStand-v0", randomize=WALKER_DR)
    first = draws(env, 3)
    assert draws(env, 3) == first  # same env, reseeded
    other = make_env("UDUC/WalkerStand-v0", randomize=WALKER_DR)
    assert draws(other, 3) == first  # another instance
    assert draws(env, 4) != first
    assert len({p["thigh_length"] for p in first}) > 1  # unseeded resets continue the RNG
    env.close()
    other.close()


def test_param_rng_independent_of_task_rng():
    # cart-pole's initial state uses PCG64(SeedSequence(seed)); the parameter RNG must not draw the same numbers
    env = make_env("UDUC/CartpoleBalance-v0", randomize={"pole_length": (1.0, 2.0)})
    obs, info = env.reset(seed=0)
    u_param = info["params"]["pole_length"] - 1.0
    u_state = (float(obs[0]) + 0.05) / 0.1
    assert abs(u_param - u_state) > 1e-3


def test_log_uniform_draws_are_log_uniform():
    rng = np.random.default_rng(0)
    r = RandomRange("joint_damping", 0.1, 10.0, "log")
    values = np.array([r.sample(rng) for _ in range(4000)])
    assert values.min() >= 0.1 and values.max() <= 10.0
    z = np.sort((np.log(values) - math.log(0.1)) / (math.log(10.0) - math.log(0.1)))
    ks = np.max(np.abs(z - (np.arange(1, z.size + 1) / z.size)))
    assert ks < 1.36 / math.sqrt(z.size) * 1.5  # ~KS 5% critical value, with margin (fixed seed)
    assert abs(np.median(values) - 1.0) < 0.15  # the geometric mean, not the arithmetic 5.05
    uniform = np.array([RandomRange("x", 0.1, 10.0).sample(rng) for _ in range(4000)])
    assert abs(np.median(uniform) - 5.05) < 0.4


def test_log_uniform_through_env_within_bounds():
    env = make_env("UDUC/CartpoleBalance-v0", randomize={"pole_mass": (0.05, 10.0, "log")})
    env.reset(seed=0)
    values = np.array([env.reset()[1]["params"]["pole_mass"] for _ in range(1000)])
    assert values.min() >= 0.05 and values.max() <= 10.0
    z = (np.log(values) - math.log(0.05)) / (math.log(10.0) - math.log(0.05))
    hist, _ = np.histogram(z, bins=5, range=(0, 1))
    assert hist.min() > 150 and hist.max() < 250  # 200 expected per bin


def test_quantized_geometry_and_continuous_coefficients():
    env = make_env("UDUC/WalkerStand-v0", randomize=WALKER_DR)
    assert env.resolution == {
        "thigh_length": DEFAULT_RESOLUTION,
        "joint_damping": 0.0,
        "contact_friction": 0.0,
    }
    env.reset(seed=0)
    thighs, dampings = [], []
    for _ in range(20):
        params = env.reset()[1]["params"]
        thighs.append(params["thigh_length"])
        dampings.append(params["joint_damping"])
    for t in thighs:
        assert 0.15 <= t <= 0.4
        assert t == float(f"{round(t / DEFAULT_RESOLUTION) * DEFAULT_RESOLUTION:.12g}")
    assert any(d != round(d, 6) for d in dampings)
    exact = make_env("UDUC/WalkerStand-v0", randomize={"thigh": (0.15, 0.4)}, resolution=0)
    params = exact.reset(seed=0)[1]["params"]
    assert params["thigh_length"] != round(params["thigh_length"], 6)
    ref = make_env("UDUC/WalkerStand-v0", **params)
    _assert_same_model(_raw(exact), _raw(ref))
    for e in (env, exact, ref):
        e.close()
    r = RandomRange("thigh_length", 0.1234, 0.2, resolution=0.01)
    assert r.quantize(0.1234) == 0.13 and r.quantize(0.2) == 0.2  # clamped to the grid inside [lo, hi]


# ------------------------------------------------------------------------------- errors before MuJoCo


@pytest.mark.parametrize(
    ("env_id", "randomize", "kwargs", "match"),
    [
        ("UDUC/WalkerStand-v0", {"head_size": (0.1, 0.2)}, {}, "valid parameters: thigh_length"),
        ("UDUC/WalkerStand-v0", {"thigh": (-0.1, 0.2)}, {}, r"must be > 0.*valid range of thigh_length"),
        (
            "UDUC/WalkerStand-v0",
            {"damping": (-1.0, 2.0)},
            {},
            r"must be >= 0.*paper test range \[0.1, 10.0\]",
        ),
        ("UDUC/WalkerStand-v0", {"thigh": (0.4, 0.15)}, {}, r"inverted range.*valid range of thigh_length"),
        ("UDUC/WalkerStand-thigh0.4-v0", {"thigh": (0.15, 0.4)}, {}, "fixed to 0.4 by the env ID"),
        ("UDUC/WalkerStand-v0", {"thigh": (0.15, 0.4)}, {"thigh_length": 0.3}, "also given as a keyword"),
        ("UDUC/WalkerStand-v0", {"thigh": (0.15, 0.4), "thigh_length": (0.2, 0.3)}, {}, "randomized twice"),
        ("UDUC/WalkerStand-v0", {"damping": (0.0, 2.0, "log")}, {}, "needs lo > 0"),
        ("UDUC/WalkerStand-v0", {"damping": (0.1, 2.0, "normal")}, {}, "valid choices: 'uniform', 'log'"),
        ("UDUC/WalkerStand-v0", {"damping": 0.5}, {}, r"must be \(lo, hi\)"),
        ("UDUC/WalkerStand-v0", {}, {}, "non-empty mapping"),
        ("UDUC/WalkerStand-v0", {"thigh": (0.15, 0.4)}, {"resolution": -1}, "resolution of thigh_length"),
        ("UDUC/WalkerStand-v0", {"thigh": (0.15, 0.4)}, {"resolution": {"torso": 0.01}}, "is not randomized"),
        ("UDUC/WalkerStand-v0", {"thigh": (0.1501, 0.1502)}, {}, "no multiple of the resolution"),
        ("UDUC/CartpoleBalance-v0", {"length": (0.5, 0.0)}, {}, "must be > 0"),
        ("Pendulum-v1", {"thigh": (0.15, 0.4)}, {}, "valid tasks"),
    ],
)
def test_bad_randomize_raises_one_clear_error_before_mujoco(env_id, randomize, kwargs, match, monkeypatch):
    import sb3_uduc.envs.dmc as dmc
    import sb3_uduc.envs.randomized.model_patching as model_patching

    def _no_mujoco(*args, **kwargs):
        raise AssertionError("MuJoCo touched before validation")

    monkeypatch.setattr(dmc, "build_physics", _no_mujoco)
    monkeypatch.setattr(model_patching, "_compile_small", _no_mujoco)
    with pytest.raises(EnvSpecError, match=match):
        make_env(env_id, randomize=randomize, **kwargs)


def test_out_of_test_range_bound_warns_like_fixed_values():
    with pytest.warns(OutOfTestRangeWarning, match="outside the paper's test range"):
        env = make_env("UDUC/CartpoleBalance-v0", randomize={"pole_length": (0.5, 4.0)})
    with warnings.catch_warnings():
        warnings.simplefilter("error", OutOfTestRangeWarning)
        values = [env.reset(seed=s)[1]["params"]["pole_length"] for s in range(20)]
        make_env("UDUC/CartpoleBalance-v0", randomize={"pole_length": (0.5, 3.0)})
    assert max(values) > 3.0  # not clipped to the test range


# ------------------------------------------------------------------------------- checkers & cache


@pytest.mark.parametrize(
    ("env_id", "randomize"),
    [("UDUC/WalkerStand-v0", WALKER_DR), ("UDUC/CartpoleBalance-v0", {"mass": (0.05, 10.0, "log")})],
)
def test_env_checkers(env_id, randomize):
    from gymnasium.utils.env_checker import check_env as gym_check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = make_env(env_id, randomize=randomize)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # unbounded Box observations, "env is wrapped"
        gym_check_env(env, skip_render_check=True)
        sb3_check_env(env, warn=False)
    remade = env.spec.make()  # the wrapper records its arguments: gymnasium can rebuild it
    assert isinstance(remade, RandomizedEnv) and remade.ranges == env.ranges
    assert remade.reset(seed=3)[1]["params"] == env.reset(seed=3)[1]["params"]
    remade.close()
    env.close()


def test_wrap_built_env():
    base = make_env("UDUC/WalkerWalk-damping5-v0")
    env = RandomizedEnv(base, {"thigh": (0.15, 0.4)})
    params = env.reset(seed=0)[1]["params"]
    assert params["joint_damping"] == 5.0
    ref = make_env("UDUC/WalkerWalk-v0", **params)
    _assert_same_model(_raw(env), _raw(ref))
    with pytest.raises(EnvSpecError, match=r"fixed to 5\.0 by the wrapped env"):
        RandomizedEnv(make_env("UDUC/WalkerWalk-damping5-v0"), {"damping": (1.0, 2.0)})
    env.close()
    ref.close()


def test_patch_cache_stays_bounded():
    cache = ModelPatchCache(maxsize=4)
    env = RandomizedEnv("UDUC/WalkerStand-v0", {"thigh": (0.15, 0.4), "torso": (0.2, 0.5)}, cache=cache)
    env.reset(seed=0)
    for _ in range(40):
        _, info = env.reset()
        assert len(cache) <= 4
    stats = cache.info()
    assert stats["size"] == 4 and stats["maxsize"] == 4 and stats["misses"] > 4
    assert 0 < stats["nbytes"] < 4 * 64 * 1024
    ref = make_env("UDUC/WalkerStand-v0", **info["params"])  # still exact after evictions
    _assert_same_model(_raw(env), _raw(ref))
    # a revisited value is a hit
    hits = cache.hits
    for seed in (0, 1, 0):
        env.reset(seed=seed)
    assert cache.hits > hits
    cache.maxsize = 2
    assert len(cache) == 2
    with pytest.raises(EnvSpecError, match="maxsize"):
        cache.maxsize = 0
    env.close()
    ref.close()
