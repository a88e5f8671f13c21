"""Task suite input errors: mistyped names, non-number values, keywords contradicting the ID."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

import sb3_uduc  # noqa: F401  (registers the UDUC IDs)
from sb3_uduc.envs import EnvSpecError, EnvSpecTypeError, make_env, parse_env_id


@pytest.fixture
def no_mujoco(monkeypatch):
    """Fail the test if a dm_control physics is built (every error here must come before MuJoCo)."""
    import sb3_uduc.envs.dmc as dmc

    def _no_mujoco(*args, **kwargs):
        raise AssertionError("MuJoCo touched before validation")

    monkeypatch.setattr(dmc, "build_physics", _no_mujoco)


# ------------------------------------------------------------------------------------------ mistyped names


@pytest.mark.parametrize(
    ("env_id", "suggestion"),
    [
        ("walker_stnd", "'walker_stand'"),
        ("WalkerStnd", "'WalkerStand'"),
        ("humanoid_wlk", "'humanoid_walk'"),
        ("cartpole_balanse", "'cartpole_balance'"),
        ("UDUC/WalkerStnd-v0", "'UDUC/WalkerStand-v0'"),
        ("UDUC/WalkerStnd-thigh0.4-v0", "'UDUC/WalkerStand-thigh0.4-v0'"),
        ("UDUC/WalkerStand-thig0.4-v0", "'thigh'"),
    ],
)
def test_mistyped_suite_names_get_suite_suggestions(env_id, suggestion, no_mujoco):
    with pytest.raises(EnvSpecError, match="did you mean") as info:
        make_env(env_id)
    message = str(info.value)
    assert suggestion in message
    assert "Walker2d" not in message and "Humanoid-v" not in message  # gymnasium's own guesses


def test_other_gymnasium_typos_keep_gymnasium_errors():
    with pytest.raises(gymnasium.error.Error) as info:
        make_env("Walker2d-v9")  # closer to gymnasium's Walker2d-v5 than to any suite name
    assert not isinstance(info.value, EnvSpecError)


def test_get_task_suggests_the_closest_task():
    from sb3_uduc.envs import get_task

    with pytest.raises(EnvSpecError, match=r"did you mean 'walker_walk'\?.*valid tasks"):
        get_task("walker_wallk")


# ------------------------------------------------------------------------------------------ value types


@pytest.mark.parametrize(
    ("env_id", "kwargs", "match"),
    [
        ("UDUC/WalkerStand-v0", {"thigh_length": "0.4"}, r"thigh_length must be a real number.*'0\.4'.*str"),
        ("UDUC/WalkerStand-v0", {"thigh_length": True}, r"thigh_length must be a real number.*bool"),
        ("UDUC/WalkerStand-v0", {"thigh": "0.4"}, r"thigh_length must be a real number"),
        ("UDUC/HumanoidWalk-v0", {"joint_damping": None}, r"joint_damping must be a real number.*NoneType"),
        ("UDUC/CartpoleBalance-v0", {"pole_mass": "5"}, r"pole_mass must be a real number.*str"),
        ("UDUC/CartpoleBalance-v0", {"pole_length": False}, r"pole_length must be a real number.*bool"),
    ],
)
@pytest.mark.parametrize("route", ["gymnasium.make", "make_env"])
def test_non_number_values_raise_a_type_error_naming_the_valid_range(env_id, kwargs, match, route, no_mujoco):
    make = gymnasium.make if route == "gymnasium.make" else make_env
    with pytest.raises(EnvSpecTypeError, match=match) as info:
        make(env_id, **kwargs)
    assert isinstance(info.value, TypeError) and isinstance(info.value, ValueError)
    assert "paper test range" in str(info.value)


def test_numpy_and_int_values_are_accepted():
    env = gymnasium.make("UDUC/CartpoleBalance-v0", pole_mass=np.float32(2.0), pole_length=2)
    assert env.unwrapped.params == {"pole_mass": 2.0, "pole_length": 2.0}
    env.close()
    spec, params = parse_env_id("UDUC/WalkerStand-thigh0.4-damping5-v0")  # IDs are parsed to floats
    assert params == {"thigh_length": 0.4, "joint_damping": 5.0}
    assert spec.validate_params({"thigh_length": np.float64(0.3)}) == {"thigh_length": 0.3}


def test_cartpole_constructor_rejects_non_numbers():
    from sb3_uduc.envs.cartpole import CartpoleBalanceEnv

    with pytest.raises(TypeError, match="noise_std must be a real number"):
        CartpoleBalanceEnv(noise_std="0.01")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="terminate_on_fall must be True or False"):
        CartpoleBalanceEnv(terminate_on_fall="no")  # type: ignore[arg-type]


# ------------------------------------------------------------------------------------------ ID vs keywords


@pytest.mark.parametrize("route", ["gymnasium.make", "make_env"])
@pytest.mark.parametrize(
    ("env_id", "kwargs", "match"),
    [
        (
            "UDUC/WalkerStand-thigh0.4-v0",
            {"thigh_length": 0.3},
            r"UDUC/WalkerStand-thigh0\.4-v0 fixes thigh_length=0\.4, but the keyword argument thigh_length=0\.3 "
            r"contradicts it.*'UDUC/WalkerStand-thigh0\.3-v0'.*'UDUC/WalkerStand-v0', thigh_length=0\.3",
        ),
        ("UDUC/WalkerStand-thigh0.4-v0", {"thigh": 0.3}, r"fixes thigh_length=0\.4.*thigh=0\.3 contradicts"),
        ("UDUC/HumanoidWalk-head0.19-v0", {"head_size": 0.1}, r"fixes head_size=0\.19"),
        ("UDUC/CartpoleBalance-mass0.05-v0", {"pole_mass": 3.0}, r"fixes pole_mass=0\.05"),
    ],
)
def test_keywords_contradicting_the_id_are_refused(env_id, kwargs, match, route, no_mujoco):
    make = gymnasium.make if route == "gymnasium.make" else make_env
    with pytest.raises(EnvSpecError, match=match):
        make(env_id, **kwargs)


def test_keywords_contradicting_an_on_demand_id_are_refused(no_mujoco):
    with pytest.raises(EnvSpecError, match=r"fixes contact_friction=1\.2.*'UDUC/WalkerWalk-thigh0\.3-v0'"):
        make_env("UDUC/WalkerWalk-thigh0.3-friction1.2-v0", contact_friction=1.5)


@pytest.mark.parametrize("kwargs", [{}, {"thigh_length": 0.4}, {"thigh": 0.4}, {"thigh_length": 0.4000001}])
def test_the_ids_own_value_and_other_parameters_are_fine(kwargs):
    env = gymnasium.make("UDUC/WalkerStand-thigh0.4-v0", torso_length=0.35, **kwargs)
    assert env.unwrapped.params["thigh_length"] == 0.4  # the ID's value, at the ID's precision
    assert env.unwrapped.params["torso_length"] == 0.35
    assert env.unwrapped.physics.named.model.geom_size["right_thigh", 1] == pytest.approx(0.4)
    remade = gymnasium.make(env.spec)  # the recorded spec rebuilds the same env
    assert remade.unwrapped.params == env.unwrapped.params
    env.close()
    remade.close()


def test_same_parameter_twice_with_different_values_is_refused(no_mujoco):
    with pytest.raises(EnvSpecError, match="given twice with different values"):
        gymnasium.make("UDUC/WalkerStand-v0", thigh_length=0.3, thigh=0.4)


def test_randomized_env_on_a_perturbed_id_still_works():
    env = make_env("UDUC/WalkerStand-thigh0.4-v0", randomize={"torso": (0.2, 0.4)})
    _, info = env.reset(seed=0)
    assert info["params"]["thigh_length"] == 0.4 and 0.2 <= info["params"]["torso_length"] <= 0.4
    env.close()
    with pytest.raises(EnvSpecError, match=r"fixes thigh_length=0\.4"):
        make_env("UDUC/WalkerStand-thigh0.4-v0", randomize={"torso": (0.2, 0.4)}, thigh_length=0.3)
