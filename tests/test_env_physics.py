"""Task suite: each perturbation edits the built MuJoCo model as specified, changes the dynamics,
and the nominal task is identical to stock dm_control."""

from __future__ import annotations

import numpy as np
import pytest
from dm_control import suite

import sb3_uduc  # noqa: F401
from sb3_uduc.envs import TASKS, make_env
from sb3_uduc.envs.dmc import build_physics, make_dm_env

WALKER_HINGES = ["right_hip", "right_knee", "right_ankle", "left_hip", "left_knee", "left_ankle"]
WALKER_ROOTS = ["rootz", "rootx", "rooty"]


def _stock_physics(domain: str):
    return suite.load(domain, "walk").physics


# NB: keep a reference to each Physics while using its ``named`` views (they hold weak references).


def _flat(obs) -> np.ndarray:
    return np.concatenate([np.asarray(v, dtype=np.float32).ravel() for v in obs.values()])


# --------------------------------------------------------------------------------------- nominal == stock


@pytest.mark.parametrize("env_id", ["UDUC/WalkerStand-v0", "UDUC/WalkerWalk-v0", "UDUC/HumanoidWalk-v0"])
def test_nominal_equals_stock_dm_control(env_id):
    spec = TASKS[env_id.split("/")[1].split("-")[0]]
    seed = 3
    stock = suite.load(spec.domain, spec.task, task_kwargs={"random": seed})
    ours = make_env(env_id)
    # nominal values given explicitly must not edit anything either
    explicit = make_env(env_id, **spec.nominal_params)
    # float32 actions (the env's action dtype), fed to stock dm_control as the same float64 values
    actions = np.random.default_rng(1).uniform(-1, 1, size=(30, spec.act_dim)).astype(np.float32)
    ts = stock.reset()
    obs, _ = ours.reset(seed=seed)
    obs2, _ = explicit.reset(seed=seed)
    np.testing.assert_array_equal(obs, _flat(ts.observation))
    np.testing.assert_array_equal(obs2, obs)
    for a in actions:
        ts = stock.step(a.astype(np.float64))
        obs, reward, *_ = ours.step(a)
        obs2, *_ = explicit.step(a)
        np.testing.assert_array_equal(obs, _flat(ts.observation))
        np.testing.assert_array_equal(obs2, obs)
        assert reward == ts.reward
    for field in ("geom_size", "geom_pos", "body_pos", "body_mass", "dof_damping", "geom_friction"):
        np.testing.assert_array_equal(
            getattr(ours.unwrapped.physics.model, field), getattr(stock.physics.model, field)
        )
    ours.close()
    explicit.close()


def test_observation_order_is_dm_control_dict_order():
    env = make_env("UDUC/HumanoidWalk-v0")
    assert env.unwrapped.obs_keys == (
        "joint_angles", "head_height", "extremities", "torso_vertical", "com_velocity", "velocity",
    )  # fmt: skip
    assert make_env("UDUC/WalkerWalk-v0").unwrapped.obs_keys == ("orientations", "height", "velocity")
    env.close()


# ----------------------------------------------------------------------------------- edits of the model


@pytest.mark.parametrize("thigh", [0.1, 0.4, 0.7])
def test_walker_thigh_length_edit(thigh):
    stock_phys, phys = _stock_physics("walker"), build_physics("WalkerWalk", {"thigh_length": thigh})
    stock, m = stock_phys.named.model, phys.named.model
    for side in ("right", "left"):
        np.testing.assert_allclose(m.geom_size[f"{side}_thigh", :2], [0.05, thigh])
        np.testing.assert_allclose(m.geom_pos[f"{side}_thigh"], [0, 0, -thigh])
        np.testing.assert_allclose(m.body_pos[f"{side}_leg"], [0, 0, -(0.25 + 2 * thigh)])
        # mass follows the geometry
        assert (m.body_mass[f"{side}_thigh"] > stock.body_mass[f"{side}_thigh"]) == (thigh > 0.225)
    np.testing.assert_allclose(m.body_pos["left_thigh"], [0, 0.05, -0.3])
    np.testing.assert_allclose(m.body_pos["right_thigh"], [0, -0.05, -0.3])
    # start height raised by the added leg length (2 * (L - 0.225)), never lowered
    np.testing.assert_allclose(m.body_pos["torso"], [0, 0, 1.3 + max(0.0, 2 * (thigh - 0.225))])
    rwrl = build_physics("WalkerWalk", {"thigh_length": thigh}, raise_start_height=False)
    np.testing.assert_allclose(rwrl.named.model.body_pos["torso"], [0, 0, 1.3])


@pytest.mark.parametrize("torso", [0.1, 0.6])
def test_walker_torso_length_edit(torso):
    stock_phys, phys = _stock_physics("walker"), build_physics("WalkerStand", {"torso_length": torso})
    stock, m = stock_phys.named.model, phys.named.model
    np.testing.assert_allclose(m.geom_size["torso", :2], [0.07, torso])
    np.testing.assert_allclose(m.body_pos["right_thigh"], [0, -0.05, -torso])
    np.testing.assert_allclose(m.body_pos["left_thigh"], [0, 0.05, -torso])  # RWRL's bug puts it at -0.05
    np.testing.assert_allclose(m.body_pos["torso"], [0, 0, 1.3 + max(0.0, torso - 0.3)])
    assert (m.body_mass["torso"] > stock.body_mass["torso"]) == (torso > 0.3)
    np.testing.assert_array_equal(m.geom_size["right_thigh"], stock.geom_size["right_thigh"])


def test_walker_joint_damping_edit():
    phys = build_physics("WalkerWalk", {"joint_damping": 5.0})
    m = phys.named.model
    for j in WALKER_HINGES:
        assert m.dof_damping[j] == 5.0
    for j in WALKER_ROOTS:
        assert m.dof_damping[j] == 0.0


def test_walker_contact_friction_edit():
    stock_phys, phys = _stock_physics("walker"), build_physics("WalkerWalk", {"contact_friction": 1.2})
    stock = stock_phys.model
    np.testing.assert_allclose(phys.model.geom_friction[:, 0], 1.2)  # every geom incl. the floor
    np.testing.assert_array_equal(phys.model.geom_friction[:, 1:], stock.geom_friction[:, 1:])
    assert phys.named.model.geom_friction["floor", 0] == 1.2


def test_humanoid_head_size_edit():
    stock_phys, phys = _stock_physics("humanoid"), build_physics("HumanoidWalk", {"head_size": 0.15})
    stock, m = stock_phys.named.model, phys.named.model
    assert m.geom_size["head", 0] == pytest.approx(0.15)
    assert m.body_mass["head"] > stock.body_mass["head"]
    assert m.body_mass["torso"] == stock.body_mass["torso"]


def test_humanoid_joint_damping_edit_changes_body_class_only():
    stock = _stock_physics("humanoid")
    m = build_physics("HumanoidWalk", {"joint_damping": 1.0})
    names = [stock.model.id2name(stock.model.dof_jntid[i], "joint") for i in range(stock.model.nv)]
    changed = {
        n for n, a, b in zip(names, stock.model.dof_damping, m.model.dof_damping, strict=True) if a != b
    }
    assert changed == {
        f"{side}_{j}"
        for side in ("right", "left")
        for j in ("knee", "ankle_y", "ankle_x", "shoulder1", "shoulder2", "elbow")
    }
    for n in changed:
        assert m.named.model.dof_damping[n] == 1.0 and stock.named.model.dof_damping[n] == 0.2
    for n in ("abdomen_z", "abdomen_y", "abdomen_x", "right_hip_x", "left_hip_y"):
        assert m.named.model.dof_damping[n] == 5.0


def test_humanoid_contact_friction_edit():
    stock_phys, phys = _stock_physics("humanoid"), build_physics("HumanoidWalk", {"contact_friction": 0.5})
    stock, m = stock_phys.model, phys.model
    np.testing.assert_allclose(m.geom_friction[:, 0], 0.5)  # floor and every body geom
    np.testing.assert_array_equal(m.geom_friction[:, 1:], stock.geom_friction[:, 1:])
    # stock effective body-floor friction = max(0.7, 1.0) = the nominal 1.0
    assert stock.geom_friction[0, 0] == 1.0 and np.all(stock.geom_friction[1:, 0] == 0.7)


@pytest.mark.parametrize("thigh", [0.4, 0.7])
def test_raised_start_height_avoids_starting_in_the_floor(thigh):
    def penetrating_resets(raise_start_height: bool) -> int:
        env = make_dm_env("WalkerStand", {"thigh_length": thigh}, raise_start_height)
        n = 0
        for seed in range(40):
            env.task._random = np.random.RandomState(seed)
            env.reset()
            con = env.physics.data.contact
            n += bool(np.any(con.dist[(con.geom1 == 0) | (con.geom2 == 0)] < 0))
        return n

    assert penetrating_resets(True) == 0
    assert penetrating_resets(False) > 0  # the trap this fixes (RWRL behaviour)


# -------------------------------------------------------------------------------- dynamics change


def _settled_state(env_id: str, n_steps: int = 40) -> tuple[np.ndarray, np.ndarray]:
    env = make_env(env_id)
    env.reset(seed=0)
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    for _ in range(n_steps):  # falls onto the floor: contacts present
        env.step(zero)
    state = env.unwrapped.physics.get_state().copy()
    env.close()
    return state, zero


def _next_obs(env_id: str, state: np.ndarray, action: np.ndarray) -> tuple[np.ndarray, int]:
    env = make_env(env_id)
    env.reset(seed=0)
    phys = env.unwrapped.physics
    with phys.reset_context():
        phys.set_state(state)
    ncon = int(phys.data.ncon)
    obs, *_ = env.step(action)
    env.close()
    return obs, ncon


@pytest.mark.parametrize(
    ("base", "perturbed"),
    [
        ("UDUC/WalkerWalk-v0", "UDUC/WalkerWalk-thigh0.4-v0"),
        ("UDUC/WalkerWalk-v0", "UDUC/WalkerWalk-torso0.5-v0"),
        ("UDUC/WalkerWalk-v0", "UDUC/WalkerWalk-damping5-v0"),
        ("UDUC/WalkerWalk-v0", "UDUC/WalkerWalk-friction0.05-v0"),
        ("UDUC/HumanoidWalk-v0", "UDUC/HumanoidWalk-head0.15-v0"),
        ("UDUC/HumanoidWalk-v0", "UDUC/HumanoidWalk-damping1-v0"),
        ("UDUC/HumanoidWalk-v0", "UDUC/HumanoidWalk-friction0.05-v0"),
    ],
)
def test_each_perturbation_changes_the_dynamics(base, perturbed):
    state, _ = _settled_state(base)
    action = (
        np.random.default_rng(0).uniform(-1, 1, size=TASKS[base[5:].split("-")[0]].act_dim).astype(np.float32)
    )
    ref, ncon = _next_obs(base, state, action)
    assert ncon > 0  # the state touches the floor, so friction matters
    again, _ = _next_obs(base, state, action)
    np.testing.assert_array_equal(ref, again)  # the comparison itself is deterministic
    new, _ = _next_obs(perturbed, state, action)
    assert np.max(np.abs(new - ref)) > 1e-4
