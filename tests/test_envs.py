"""Task suite: IDs, registration, validation, seeding, checkers, truncation, rendering."""

from __future__ import annotations

import importlib.util
import warnings

import gymnasium
import numpy as np
import pytest

import sb3_uduc  # registers the UDUC IDs
from sb3_uduc.envs import (
    EXAMPLE_IDS,
    GRID_SIZE,
    TASK_ALIASES,
    TASKS,
    EnvSpecError,
    OutOfTestRangeWarning,
    all_grid_ids,
    ensure_registered,
    format_env_id,
    format_value,
    is_uduc_id,
    make_env,
    parse_env_id,
    termination_fn,
)

HAS_CARTPOLE = importlib.util.find_spec("sb3_uduc.envs.cartpole") is not None
DMC_BASE_IDS = [t.base_id for t in TASKS.values() if t.domain != "cartpole"]
BASE_IDS = [t.base_id for t in TASKS.values()]
SAMPLE_PERTURBED_IDS = [
    "UDUC/WalkerStand-thigh0.4-v0",
    "UDUC/WalkerWalk-thigh0.3-friction1.2-v0",
    "UDUC/WalkerWalk-torso0.6-damping5-v0",
    "UDUC/HumanoidWalk-head0.15-v0",
    "UDUC/HumanoidWalk-friction0.5-damping1-v0",
]


def _maybe_skip(env_id: str) -> None:
    if "Cartpole" in env_id and not HAS_CARTPOLE:
        pytest.skip("sb3_uduc.envs.cartpole not written yet")


# ----------------------------------------------------------------------------------------- specs & IDs


def test_task_table_matches_the_paper():
    assert set(TASKS) == {"WalkerStand", "WalkerWalk", "HumanoidWalk", "CartpoleBalance"}
    assert TASK_ALIASES == {
        "walker_stand": "WalkerStand",
        "walker_walk": "WalkerWalk",
        "humanoid_walk": "HumanoidWalk",
        "cartpole_balance": "CartpoleBalance",
    }
    dims = {
        name: (t.obs_dim, t.act_dim, t.max_episode_steps, t.max_episode_reward) for name, t in TASKS.items()
    }
    assert dims == {
        "WalkerStand": (24, 6, 1000, 1000.0),
        "WalkerWalk": (24, 6, 1000, 1000.0),
        "HumanoidWalk": (67, 21, 1000, 1000.0),
        "CartpoleBalance": (4, 1, 100, 100.0),
    }
    shorts = {name: [p.short for p in t.params.values()] for name, t in TASKS.items()}
    assert shorts["WalkerStand"] == ["thigh", "torso", "damping", "friction"]
    assert shorts["HumanoidWalk"] == ["head", "friction", "damping"]
    assert shorts["CartpoleBalance"] == ["mass", "length"]
    grid = TASKS["WalkerStand"].params["joint_damping"].test_grid()
    np.testing.assert_allclose(grid, np.linspace(0.1, 10.0, 20))


def test_humanoid_range_conventions():
    friction = TASKS["HumanoidWalk"].params["contact_friction"]
    damping = TASKS["HumanoidWalk"].params["joint_damping"]
    assert friction.range_for("paper") == (0.01, 2.5) and friction.range_for("rwrl") == (0.05, 1.2)
    assert damping.range_for("paper") == (0.05, 1.2) and damping.range_for("rwrl") == (0.01, 2.5)
    np.testing.assert_allclose(damping.test_grid(convention="rwrl"), np.linspace(0.01, 2.5, 20))
    # walker parameters have one convention only
    thigh = TASKS["WalkerWalk"].params["thigh_length"]
    assert thigh.range_for("rwrl") == thigh.range_for("paper")
    with pytest.raises(ValueError, match="paper, rwrl"):
        friction.range_for("other")


@pytest.mark.parametrize(
    ("value", "text"),
    [(0.4, "0.4"), (0.1, "0.1"), (5.0, "5"), (10.0, "10"), (0.225, "0.225"), (2.5, "2.5"), (0.0, "0"),
     (np.linspace(0.1, 0.7, 20)[1], "0.13158"), (1e-7, "0.0000001"), (123456.0, "123460")],
)  # fmt: skip
def test_format_value(value, text):
    assert format_value(value) == text
    assert format_value(float(text)) == text  # idempotent / round-trips


def test_grid_ids_registered_and_round_trip():
    ids = all_grid_ids()
    assert len(all_grid_ids(include_rwrl=False)) == sum(len(t.params) * GRID_SIZE for t in TASKS.values())
    # + the RWRL-convention grids of the humanoid's friction and damping (a few values coincide)
    assert (
        len(all_grid_ids(include_rwrl=False)) + GRID_SIZE
        < len(ids)
        <= len(all_grid_ids(False)) + 2 * GRID_SIZE
    )
    for env_id in [*BASE_IDS, *ids, *EXAMPLE_IDS]:
        assert env_id in gymnasium.registry, env_id
        spec, params = parse_env_id(env_id)
        assert format_env_id(spec, params) == env_id
    for spec in TASKS.values():
        for p in spec.params.values():
            for v in p.test_grid():
                env_id = format_env_id(spec, {p.name: v})
                assert parse_env_id(env_id)[1][p.name] == pytest.approx(v, rel=5e-5)


def test_parse_multi_param_and_aliases():
    spec, params = parse_env_id("UDUC/WalkerWalk-thigh0.3-friction1.2-v0")
    assert spec.name == "WalkerWalk" and params == {"thigh_length": 0.3, "contact_friction": 1.2}
    # any order in, canonical order out
    _, params2 = parse_env_id("UDUC/WalkerWalk-friction1.2-thigh0.3-v0")
    assert list(params2) == ["thigh_length", "contact_friction"]
    assert format_env_id("walker_walk", {"friction": 1.2, "thigh_length": 0.3}) == (
        "UDUC/WalkerWalk-thigh0.3-friction1.2-v0"
    )
    assert parse_env_id("humanoid_walk") == (TASKS["HumanoidWalk"], {})
    assert parse_env_id("UDUC/HumanoidWalk-v0") == (TASKS["HumanoidWalk"], {})
    assert ensure_registered("walker_stand") == "UDUC/WalkerStand-v0"
    assert ensure_registered("WalkerStand-thigh0.45-v0") == "UDUC/WalkerStand-thigh0.45-v0"
    assert not is_uduc_id("Pendulum-v1") and not is_uduc_id("Walker2d-v5")


@pytest.mark.parametrize(
    ("env_id", "match"),
    [
        ("UDUC/Hopper-v0", "valid tasks: UDUC/WalkerStand-v0"),
        ("UDUC/HumanoidWalk-thigh0.3-v0", "valid parameters: head_size"),
        ("UDUC/WalkerStand-thigh0-v0", "must be > 0"),
        ("UDUC/WalkerStand-torso-0.2-v0", "must be > 0"),
        ("UDUC/HumanoidWalk-head0-v0", "must be > 0"),
        ("UDUC/WalkerWalk-damping-1-v0", "must be >= 0"),
        ("UDUC/WalkerWalk-friction-0.5-v0", "must be >= 0"),
        ("UDUC/CartpoleBalance-mass0-v0", "must be > 0"),
        ("UDUC/CartpoleBalance-length-1-v0", "must be > 0"),
        ("UDUC/WalkerStand-thigh0.3-thigh0.4-v0", "twice"),
        ("UDUC/WalkerStand-thigh_length0.4-v0", "short parameter names"),
        ("UDUC/WalkerStand-thigh0.4", "Malformed env ID"),
        ("UDUC/WalkerStand-thighx-v0", "Malformed env ID"),
    ],
)
def test_bad_ids_raise_one_clear_error(env_id, match, monkeypatch):
    import sb3_uduc.envs.dmc as dmc

    def _no_mujoco(*args, **kwargs):
        raise AssertionError("MuJoCo touched before validation")

    monkeypatch.setattr(dmc, "build_physics", _no_mujoco)
    with pytest.raises(ValueError, match=match):
        make_env(env_id)
    assert env_id not in gymnasium.registry


@pytest.mark.parametrize(
    ("env_id", "kwargs", "match"),
    [
        ("UDUC/WalkerStand-v0", {"thigh_length": -0.1}, "must be > 0"),
        ("UDUC/WalkerStand-v0", {"contact_friction": -1.0}, "must be >= 0"),
        ("UDUC/HumanoidWalk-v0", {"thigh_length": 0.3}, "valid parameters: head_size"),
        ("UDUC/WalkerStand-v0", {"thigh_length": float("nan")}, "finite"),
        ("UDUC/WalkerStand-v0", {"render_mode": "depth_array"}, "valid choices: None, rgb_array"),
    ],
)
@pytest.mark.filterwarnings("ignore:.*render_mode.*:UserWarning")
def test_bad_kwargs_raise_before_mujoco(env_id, kwargs, match, monkeypatch):
    import sb3_uduc.envs.dmc as dmc

    def _no_mujoco(*args, **kwargs):
        raise AssertionError("MuJoCo touched before validation")

    monkeypatch.setattr(dmc, "build_physics", _no_mujoco)
    with pytest.raises(EnvSpecError, match=match):
        gymnasium.make(env_id, **kwargs)


def test_out_of_range_warns_and_is_not_clipped():
    with pytest.warns(OutOfTestRangeWarning, match="outside the paper's test range"):
        env = make_env("UDUC/WalkerStand-thigh0.8-v0")
    model = env.unwrapped.physics.named.model
    assert model.geom_size["right_thigh", 1] == pytest.approx(0.8)
    env.close()
    with warnings.catch_warnings():  # in-range grid values do not warn
        warnings.simplefilter("error", OutOfTestRangeWarning)
        parse_env_id("UDUC/WalkerStand-thigh0.7-v0")


def test_on_demand_registration_and_kwargs_route():
    env_id = "UDUC/WalkerWalk-thigh0.31234-friction1.1-v0"
    assert env_id not in gymnasium.registry
    env = make_env(env_id)
    assert env_id in gymnasium.registry
    assert env.unwrapped.params["thigh_length"] == 0.31234
    assert env.unwrapped.params["contact_friction"] == 1.1
    assert env.unwrapped.params["joint_damping"] == 0.1  # nominal
    assert env.spec is not None and env.spec.max_episode_steps == 1000
    env.close()
    env2 = gymnasium.make("UDUC/WalkerStand-v0", thigh_length=0.4)
    env3 = gymnasium.make("UDUC/WalkerStand-thigh0.4-v0")
    np.testing.assert_array_equal(
        env2.unwrapped.physics.model.geom_size, env3.unwrapped.physics.model.geom_size
    )
    np.testing.assert_array_equal(
        env2.unwrapped.physics.model.body_mass, env3.unwrapped.physics.model.body_mass
    )
    env2.close()
    env3.close()


# Off-grid values (not on a registered ID's grid): gymnasium's own lookup answered "Did you mean: CartpoleBalance-mass0.05?".
OFF_GRID_IDS = [
    "UDUC/CartpoleBalance-mass5-v0",
    "UDUC/WalkerWalk-damping7-v0",
    "UDUC/WalkerStand-thigh9-v0",
    "UDUC/HumanoidWalk-head0.111-friction0.3-v0",
]


@pytest.mark.parametrize("env_id", OFF_GRID_IDS)
@pytest.mark.filterwarnings("ignore::sb3_uduc.envs.OutOfTestRangeWarning")
def test_plain_gymnasium_spec_accepts_every_valid_suite_id(env_id):
    gymnasium.registry.pop(env_id, None)  # as in a fresh process
    spec = gymnasium.spec(env_id)
    assert spec.id == env_id
    assert spec.kwargs["id_params"] == parse_env_id(env_id)[1]


def test_plain_gymnasium_make_and_make_vec_accept_on_demand_ids_with_kwargs():
    env_id = "UDUC/CartpoleBalance-mass5-v0"
    gymnasium.registry.pop(env_id, None)
    env = gymnasium.make(env_id, pole_length=2.0)
    assert env.spec is not None and env.spec.id == env_id
    assert (env.unwrapped.pole_mass, env.unwrapped.pole_length) == (5.0, 2.0)
    env.close()
    with pytest.raises(EnvSpecError, match="contradicts"):
        gymnasium.make(env_id, pole_mass=2.0)
    gymnasium.registry.pop("UDUC/CartpoleBalance-mass6-v0", None)
    vec = gymnasium.make_vec("UDUC/CartpoleBalance-mass6-v0", num_envs=2)
    assert vec.num_envs == 2
    vec.close()
    env = gymnasium.make("sb3_uduc:UDUC/CartpoleBalance-mass7-v0")  # gymnasium's "module:ID" form
    assert env.unwrapped.pole_mass == 7.0
    env.close()


@pytest.mark.parametrize(
    ("env_id", "match"),
    [
        ("UDUC/WalkerStand-thigh-0.4-v0", "must be > 0"),
        ("UDUC/WalkerWalk-damping-7-v0", "must be >= 0"),
        ("UDUC/CartpoleBalance-mass0-v0", "must be > 0"),
        ("UDUC/WalkerStnd-thigh0.4-v0", "did you mean 'UDUC/WalkerStand-thigh0.4-v0'"),
    ],
)
@pytest.mark.parametrize("lookup", ["make", "spec"])
def test_plain_gymnasium_gives_the_suites_error_for_invalid_ids(env_id, match, lookup, monkeypatch):
    import sb3_uduc.envs.dmc as dmc

    monkeypatch.setattr(dmc, "build_physics", lambda *a, **k: pytest.fail("MuJoCo touched before validation"))
    with pytest.raises(EnvSpecError, match=match) as info:
        getattr(gymnasium, lookup)(env_id)
    assert "Did you mean" not in str(info.value)  # gymnasium's guess at another registered value
    assert env_id not in gymnasium.registry


def test_gymnasium_still_resolves_ids_through_the_wrapped_lookups():
    """Fails when a gymnasium release stops routing make/make_vec/spec through the lookups the hook wraps."""
    import gymnasium.envs.registration as registration

    from sb3_uduc.envs import GYMNASIUM_LOOKUPS

    for name in GYMNASIUM_LOOKUPS:
        assert getattr(registration, name).__sb3_uduc_on_demand__
    assert gymnasium.spec is registration.spec and gymnasium.envs.spec is registration.spec
    for function in (registration.make, registration.make_vec):
        assert function.__globals__ is vars(registration) and "_find_spec" in function.__code__.co_names
    assert gymnasium.make is registration.make and gymnasium.make_vec is registration.make_vec
    from sb3_uduc.envs import install_gymnasium_hook

    install_gymnasium_hook()  # idempotent: no second wrapper
    assert not getattr(registration._find_spec.__wrapped__, "__sb3_uduc_on_demand__", False)


def test_one_out_of_range_value_warns_once_per_make():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        make_env("UDUC/WalkerStand-thigh0.81-v0").close()
        make_env("UDUC/CartpoleBalance-v0", pole_mass=20.0).close()
        gymnasium.make("UDUC/WalkerStand-v0", torso_length=0.9).close()
    messages = [str(w.message) for w in caught if issubclass(w.category, OutOfTestRangeWarning)]
    assert len(messages) == 3, messages
    assert "thigh_length=0.81" in messages[0] and "pole_mass=20.0" in messages[1]
    assert "torso_length=0.9" in messages[2]


def test_register_envs_is_idempotent_and_exposed_at_top_level():
    from sb3_uduc.envs import register_envs

    n = len(gymnasium.registry)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # gymnasium warns when an ID is overridden
        register_envs()
    assert len(gymnasium.registry) == n
    assert sb3_uduc.make_env is make_env and sb3_uduc.TASKS is TASKS and sb3_uduc.parse_env_id is parse_env_id


def test_make_env_passes_other_ids_through():
    env = make_env("Pendulum-v1")
    assert env.spec is not None and env.spec.id == "Pendulum-v1"
    env.close()


def test_termination_fn():
    obs = np.zeros((7, 24), dtype=np.float32)
    done = termination_fn("UDUC/WalkerWalk-thigh0.4-v0")(obs)
    assert done.shape == (7,) and done.dtype == bool and not done.any()
    assert not termination_fn("humanoid_walk")(np.ones((3, 5, 67))).any()
    assert termination_fn("humanoid_walk")(np.ones((3, 5, 67))).shape == (3, 5)
    if HAS_CARTPOLE:
        fn = termination_fn("UDUC/CartpoleBalance-mass5-v0")
        states = np.array([[0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [3.0, 0.0, 0.0, 0.0]])
        np.testing.assert_array_equal(np.asarray(fn(states)), [False, True, True])


# ------------------------------------------------------------------------------------------ env behaviour


@pytest.mark.parametrize(
    "env_id", BASE_IDS + SAMPLE_PERTURBED_IDS + ["UDUC/CartpoleBalance-mass5-length2-v0"]
)
def test_env_checkers(env_id):
    _maybe_skip(env_id)
    from gymnasium.utils.env_checker import check_env as gym_check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = make_env(env_id)
    spec = parse_env_id(env_id)[0]
    assert env.observation_space.shape == (spec.obs_dim,)
    assert env.observation_space.dtype == np.float32
    assert env.action_space.shape == (spec.act_dim,)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # unbounded Box observations
        gym_check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env.unwrapped, warn=False)
    env.close()


@pytest.mark.parametrize("env_id", [*DMC_BASE_IDS, "UDUC/WalkerStand-thigh0.4-v0", "UDUC/CartpoleBalance-v0"])
def test_reset_seed_reproducible(env_id):
    _maybe_skip(env_id)
    env = make_env(env_id)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(10, *env.action_space.shape)).astype(np.float32)

    def rollout(seed):
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for a in actions:
            obs, *_ = env.step(a)
            out.append(obs)
        return np.stack(out)

    first = rollout(7)
    np.testing.assert_array_equal(first, rollout(7))
    assert not np.array_equal(first[0], rollout(8)[0])
    env.close()


def test_walker_truncates_at_1000_and_never_terminates():
    env = make_env("UDUC/WalkerWalk-damping5-v0")
    env.reset(seed=0)
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    for t in range(1, 1001):
        obs, reward, terminated, truncated, _ = env.step(action)
        assert obs.dtype == np.float32 and 0.0 <= reward <= 1.0
        assert not terminated
        assert truncated == (t == 1000)
    env.close()


def test_envs_with_same_params_do_not_share_state():
    from sb3_uduc.envs.dmc import _template_physics

    a = make_env("UDUC/WalkerStand-torso0.5-v0")
    hits = _template_physics.cache_info().hits
    b = make_env("UDUC/WalkerStand-torso0.5-v0")
    assert _template_physics.cache_info().hits == hits + 1  # compiled once, copied per env
    assert a.unwrapped.physics.model.ptr is not b.unwrapped.physics.model.ptr
    a.reset(seed=0)
    ob, _ = b.reset(seed=0)
    for _ in range(5):
        a.step(np.ones(6, dtype=np.float32))
    np.testing.assert_array_equal(
        b.unwrapped._flatten(b.unwrapped.dm_env.task.get_observation(b.unwrapped.physics)), ob
    )
    a.close()
    b.close()


@pytest.mark.parametrize(
    "env_id", ["UDUC/WalkerStand-thigh0.4-v0", "UDUC/HumanoidWalk-v0", "UDUC/CartpoleBalance-v0"]
)
def test_render_rgb_array(env_id):
    _maybe_skip(env_id)
    env = make_env(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    try:
        frame = env.render()
    except RuntimeError as exc:  # no OpenGL backend here: skip the render tests only
        env.close()
        pytest.skip(f"no rendering backend: {exc}")
    assert isinstance(frame, np.ndarray) and frame.dtype == np.uint8
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.std() > 0
    env.close()
