"""Perturbed dm_control walker/humanoid tasks (RWRL semantics) as flat-observation gymnasium envs.

Each parameter set gets its own MJCF (edited from dm_control's stock ``walker.xml`` / ``humanoid.xml``
with lxml) and a freshly compiled :class:`~dm_control.mujoco.Physics`, so masses and inertias follow the
edited geometry. Compiling takes ~0.1 s, so compiled physics are cached per parameter set
(:func:`build_physics`, LRU); every env gets its own copy (model and data), so envs never share state.

The dm_control task classes are kept (``walker.PlanarWalker``, ``humanoid.Humanoid``: same rewards,
same episode initialisation, same 25 s / 0.025 s = 1000-step time limit), wrapped with shimmy's
``DmControlCompatibilityV0`` and flattened to one float32 vector in dm_control's observation-dict order:

* walker (24): ``orientations`` (14) | ``height`` (1) | ``velocity`` (9)
* humanoid (67): ``joint_angles`` (21) | ``head_height`` (1) | ``extremities`` (12) |
  ``torso_vertical`` (3) | ``com_velocity`` (3) | ``velocity`` (27)

Edits (``L`` = value; a parameter at exactly its nominal value is not edited, so nominal == stock):

* walker ``thigh_length``: both thigh geoms get ``size="0.05 L"``, ``pos="0 0 -L"``; both leg bodies
  move to ``z = -(0.25 + 2L)``.
* walker ``torso_length``: torso geom ``size="0.07 L"``; thigh bodies move to ``z = -L`` (right thigh
  ``y = -0.05``, left ``y = +0.05``: RWRL moves both to ``-0.05``, a bug we do not copy).
* walker start height (``raise_start_height=True``, default): the torso body starts
  ``max(0, 2 (thigh - 0.225)) + max(0, torso - 0.3)`` higher than the stock 1.3 m, i.e. raised by the
  added length below the hips/torso, so longer legs do not start inside the floor. RWRL does not do this.
* ``joint_damping``: walker: ``damping`` of the top-level ``<default><joint>`` (the 6 hinge joints; the
  root slides/hinge keep their explicit 0); humanoid: ``damping`` of the ``body`` joint class (as RWRL):
  knees, ankles, shoulders and elbows; abdomen and hips keep the ``big_joint`` damping 5.
* ``contact_friction``: sliding friction (first component) of the default geom (walker: top-level
  default; humanoid: ``body`` class) and of the floor; the torsional/rolling components stay stock.
* humanoid ``head_size``: radius of the ``head`` sphere geom.
"""

from __future__ import annotations

import functools
import os
import warnings
from collections.abc import Mapping
from typing import Any

from sb3_uduc.envs import render_backend as _render_backend

# Before dm_control is imported: on a headless machine pick EGL/OSMesa instead of dm_control's GLFW default
# (which warns about the missing DISPLAY); see sb3_uduc.envs.select_render_backend.
_render_backend.select_render_backend()

import gymnasium  # noqa: E402
import numpy as np  # noqa: E402
from dm_control.rl import control  # noqa: E402
from dm_control.suite import common, humanoid, walker  # noqa: E402
from gymnasium import spaces  # noqa: E402
from lxml import etree  # noqa: E402
from shimmy.dm_control_compatibility import DmControlCompatibilityV0  # noqa: E402

from sb3_uduc.envs.specs.errors import EnvSpecError, OutOfTestRangeWarning  # noqa: E402
from sb3_uduc.envs.specs.task_spec import TaskSpec  # noqa: E402
from sb3_uduc.envs.specs.tasks import get_task  # noqa: E402

#: Stock geometry the walker edits refer to.
WALKER_TORSO_START_Z = 1.3
WALKER_LEG_HALF_LENGTH = 0.25
WALKER_NOMINAL_THIGH = 0.225
WALKER_NOMINAL_TORSO = 0.3

RENDER_MODES = ("rgb_array",)
DEFAULT_RENDER_KWARGS: dict[str, Any] = {"height": 240, "width": 320, "camera_id": 0}


class RenderError(RuntimeError):
    """Rendering failed because no OpenGL backend is usable."""


def _find(root: etree._Element, path: str) -> etree._Element:
    node = root.find(path)
    if node is None:  # pragma: no cover - only if dm_control's XML changes
        raise RuntimeError(f"dm_control MJCF has no element {path!r}; the stock model changed")
    return node


def _set_sliding_friction(node: etree._Element, value: float) -> None:
    rest = (node.get("friction") or "").split()[1:]
    node.set("friction", " ".join([repr(float(value)), *rest]))


def _edit_walker(root: etree._Element, params: Mapping[str, float], raise_start_height: bool) -> None:
    thigh = params.get("thigh_length")
    torso = params.get("torso_length")
    if thigh is not None:
        for side in ("right", "left"):
            geom = _find(root, f".//geom[@name='{side}_thigh']")
            geom.set("size", f"0.05 {thigh!r}")
            geom.set("pos", f"0 0 {-thigh!r}")
            _find(root, f".//body[@name='{side}_leg']").set(
                "pos", f"0 0 {-(WALKER_LEG_HALF_LENGTH + 2 * thigh)!r}"
            )
    if torso is not None:
        _find(root, ".//geom[@name='torso']").set("size", f"0.07 {torso!r}")
        _find(root, ".//body[@name='right_thigh']").set("pos", f"0 -.05 {-torso!r}")
        _find(root, ".//body[@name='left_thigh']").set("pos", f"0 .05 {-torso!r}")
    if raise_start_height:
        dz = max(0.0, 2 * ((thigh if thigh is not None else WALKER_NOMINAL_THIGH) - WALKER_NOMINAL_THIGH))
        dz += max(0.0, (torso if torso is not None else WALKER_NOMINAL_TORSO) - WALKER_NOMINAL_TORSO)
        if dz > 0:
            _find(root, ".//body[@name='torso']").set("pos", f"0 0 {WALKER_TORSO_START_Z + dz!r}")
    if "joint_damping" in params:
        _find(root, "./default/joint").set("damping", repr(params["joint_damping"]))
    if "contact_friction" in params:
        _set_sliding_friction(_find(root, "./default/geom"), params["contact_friction"])
        _set_sliding_friction(_find(root, "./worldbody/geom[@name='floor']"), params["contact_friction"])


def _edit_humanoid(root: etree._Element, params: Mapping[str, float]) -> None:
    if "head_size" in params:
        _find(root, ".//geom[@name='head']").set("size", repr(params["head_size"]))
    if "joint_damping" in params:
        _find(root, "./default/default[@class='body']/joint").set("damping", repr(params["joint_damping"]))
    if "contact_friction" in params:
        _set_sliding_friction(
            _find(root, "./default/default[@class='body']/geom"), params["contact_friction"]
        )
        _set_sliding_friction(_find(root, "./worldbody/geom[@name='floor']"), params["contact_friction"])


def _perturbed(spec: TaskSpec, params: Mapping[str, float]) -> dict[str, float]:
    """Validated parameters that differ from nominal (nominal values are not edited: nominal == stock)."""
    full = spec.validate_params(params)
    return {k: v for k, v in full.items() if v != spec.params[k].nominal}


def model_xml(
    task: str | TaskSpec, params: Mapping[str, float] | None = None, raise_start_height: bool = True
) -> bytes:
    """The edited MJCF of a walker/humanoid task (stock dm_control XML when nothing is perturbed).

    :param task: task name, alias, base ID or spec (walker or humanoid)
    :param params: full or short parameter name -> value (validated)
    :param raise_start_height: walker only: raise the torso's start height by the added leg/torso length
    :return: the XML as bytes
    """
    spec = _dmc_spec(task)
    perturbed = _perturbed(spec, params or {})
    xml = common.read_model(f"{spec.domain}.xml")
    if not perturbed:
        return xml
    root = etree.fromstring(xml)
    if spec.domain == "walker":
        _edit_walker(root, perturbed, raise_start_height)
    else:
        _edit_humanoid(root, perturbed)
    return etree.tostring(root, pretty_print=True)


_PHYSICS_CLASSES = {"walker": walker.Physics, "humanoid": humanoid.Physics}


@functools.lru_cache(maxsize=64)
def _template_physics(domain: str, key: tuple[tuple[str, float], ...], raise_start_height: bool) -> Any:
    spec = next(t for t in _dmc_tasks() if t.domain == domain)
    return _PHYSICS_CLASSES[domain].from_xml_string(
        model_xml(spec, dict(key), raise_start_height), common.ASSETS
    )


def build_physics(
    task: str | TaskSpec, params: Mapping[str, float] | None = None, raise_start_height: bool = True
) -> Any:
    """A fresh Physics for a parameter set (compiled once per set, LRU-cached; each call returns an independent copy).

    :param task: task name, alias, base ID or spec (walker or humanoid)
    :param params: full or short parameter name -> value (validated)
    :param raise_start_height: walker only, see :func:`model_xml`
    :return: a ``walker.Physics`` / ``humanoid.Physics`` with its own model and data
    """
    spec = _dmc_spec(task)
    perturbed = _perturbed(spec, params or {})
    # the start-height option only matters for perturbed walker geometry; normalise the key otherwise
    raise_key = raise_start_height if spec.domain == "walker" and perturbed else True
    template = _template_physics(spec.domain, tuple(sorted(perturbed.items())), raise_key)
    return template.copy(share_model=False)


def _dmc_tasks() -> list[TaskSpec]:
    from sb3_uduc.envs.specs.tasks import TASKS

    return [t for t in TASKS.values() if t.domain in _PHYSICS_CLASSES]


def _dmc_spec(task: str | TaskSpec) -> TaskSpec:
    spec = get_task(task)
    if spec.domain not in _PHYSICS_CLASSES:
        raise EnvSpecError(
            f"{spec.name} is not a dm_control task; valid dm_control tasks: {', '.join(t.name for t in _dmc_tasks())}"
        )
    return spec


def _make_dm_task(spec: TaskSpec) -> Any:
    if spec.domain == "walker":
        speed = {"stand": 0.0, "walk": walker._WALK_SPEED, "run": walker._RUN_SPEED}[spec.task]
        return walker.PlanarWalker(move_speed=speed, random=None)
    speed = {"stand": 0.0, "walk": humanoid._WALK_SPEED, "run": humanoid._RUN_SPEED}[spec.task]
    return humanoid.Humanoid(move_speed=speed, pure_state=False, random=None)


def make_dm_env(
    task: str | TaskSpec,
    params: Mapping[str, float] | None = None,
    raise_start_height: bool = True,
    environment_kwargs: Mapping[str, Any] | None = None,
) -> control.Environment:
    """The (perturbed) raw dm_control environment of a task: the stock task class on the edited physics.

    :param task: task name, alias, base ID or spec (walker or humanoid)
    :param params: full or short parameter name -> value (validated before any physics is built)
    :param raise_start_height: walker only, see :func:`model_xml`
    :param environment_kwargs: extra ``control.Environment`` kwargs (e.g. ``flat_observation``)
    :return: a ``dm_control.rl.control.Environment`` (25 s limit, 0.025 s control step, 1000 steps)
    """
    spec = _dmc_spec(task)
    physics = build_physics(spec, params, raise_start_height)
    return control.Environment(
        physics,
        _make_dm_task(spec),
        time_limit=walker._DEFAULT_TIME_LIMIT if spec.domain == "walker" else humanoid._DEFAULT_TIME_LIMIT,
        control_timestep=walker._CONTROL_TIMESTEP if spec.domain == "walker" else humanoid._CONTROL_TIMESTEP,
        **dict(environment_kwargs or {}),
    )


class DMControlEnv(gymnasium.Env[np.ndarray, np.ndarray]):
    """A (perturbed) walker/humanoid task as a gymnasium env with flat float32 observations.

    Episodes end by truncation only (1000 steps). ``reset(seed=s)`` reseeds dm_control's task RNG
    (``RandomState(s)``, as ``suite.load(..., task_kwargs={"random": s})``), so a seeded episode is the
    stock one for the nominal task.

    :param task: ``"WalkerStand"``, ``"WalkerWalk"`` or ``"HumanoidWalk"`` (or alias/base ID)
    :param render_mode: ``None`` or ``"rgb_array"`` (headless rendering needs ``MUJOCO_GL=egl`` or ``osmesa``;
        without a display and without ``MUJOCO_GL``, :func:`sb3_uduc.envs.select_render_backend` picks one)
    :param render_kwargs: ``physics.render`` kwargs (default ``height=240, width=320, camera_id=0``)
    :param raise_start_height: walker only: start the torso higher by the added leg/torso length (default,
        see the module docstring); ``False`` reproduces RWRL (long legs may start inside the floor)
    :param environment_kwargs: extra ``dm_control.rl.control.Environment`` kwargs
    :param id_params: the parameters written in the env ID (full name -> value), passed by the registration
        of a perturbed ID; a keyword parameter that contradicts them raises :class:`EnvSpecError` (so
        ``gymnasium.make("UDUC/WalkerStand-thigh0.4-v0", thigh_length=0.3)`` is refused, the same value is fine)
    :param params: perturbed physical parameters by full (or short) name, e.g. ``thigh_length=0.4``;
        missing ones are nominal. Values must be real numbers (``int``/``float``, not ``str`` or ``bool``:
        :class:`~sb3_uduc.envs.specs.EnvSpecTypeError`); non-physical values raise :class:`EnvSpecError`,
        both before MuJoCo is touched.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 40}

    def __init__(
        self,
        task: str = "WalkerStand",
        render_mode: str | None = None,
        render_kwargs: Mapping[str, Any] | None = None,
        raise_start_height: bool = True,
        environment_kwargs: Mapping[str, Any] | None = None,
        id_params: Mapping[str, float] | None = None,
        **params: float,
    ) -> None:
        spec = _dmc_spec(task)
        perturbed = spec.merge_id_params(params, id_params)
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise EnvSpecError(
                f"Unknown render_mode {render_mode!r}; valid choices: None, {', '.join(RENDER_MODES)}"
            )
        if not isinstance(raise_start_height, (bool, np.bool_)):
            raise EnvSpecError(f"raise_start_height must be True or False, got {raise_start_height!r}")
        self.task_spec: TaskSpec = spec
        #: every parameter of the task (nominal where not perturbed), full name -> value
        self.params: dict[str, float] = {**spec.nominal_params, **perturbed}
        self.render_mode = render_mode
        with warnings.catch_warnings():  # the values were validated (and warned about) above
            warnings.simplefilter("ignore", OutOfTestRangeWarning)
            self.dm_env = make_dm_env(spec, perturbed, raise_start_height, environment_kwargs)
        self._gym_env = DmControlCompatibilityV0(
            self.dm_env,
            render_mode=None,
            render_kwargs={**DEFAULT_RENDER_KWARGS, **dict(render_kwargs or {})},
        )
        self._obs_keys: tuple[str, ...] = tuple(self.dm_env.observation_spec().keys())
        sizes = [int(np.prod(s.shape)) for s in self.dm_env.observation_spec().values()]
        obs_dim = int(sum(sizes))
        if obs_dim != spec.obs_dim:  # pragma: no cover - only if dm_control changes
            raise RuntimeError(
                f"{spec.name}: dm_control gives {obs_dim} observations, expected {spec.obs_dim}"
            )
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float32)
        act = self.dm_env.action_spec()
        self.action_space = spaces.Box(
            low=np.broadcast_to(act.minimum, act.shape).astype(np.float32),
            high=np.broadcast_to(act.maximum, act.shape).astype(np.float32),
            dtype=np.float32,
        )
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.dm_env.control_timestep())}

    @property
    def physics(self) -> Any:
        """The dm_control Physics (edited model, live data)."""
        return self.dm_env.physics

    @property
    def obs_keys(self) -> tuple[str, ...]:
        """dm_control observation keys, in the order they are concatenated."""
        return self._obs_keys

    @property
    def observation_groups(self) -> dict[str, tuple[int, int]]:
        """``{dm_control observation key: (start, stop)}`` slices of the flat observation (e.g. the walker's
        ``orientations``, ``height``, ``velocity``)."""
        groups: dict[str, tuple[int, int]] = {}
        start = 0
        for key, spec in self.dm_env.observation_spec().items():
            stop = start + int(np.prod(spec.shape))
            groups[key] = (start, stop)
            start = stop
        return groups

    def _flatten(self, obs: Mapping[str, Any]) -> np.ndarray:
        return np.concatenate([np.asarray(obs[k], dtype=np.float32).ravel() for k in self._obs_keys])

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset; ``seed`` reseeds dm_control's task RNG (reproducible initial states).

        :param seed: optional seed
        :param options: unused
        :return: ``(obs, info)``
        """
        super().reset(seed=seed)
        obs, info = self._gym_env.reset(seed=seed)
        return self._flatten(obs), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply one action (``control_timestep`` = 0.025 s).

        :param action: ``[act_dim]`` in ``[-1, 1]``
        :return: ``(obs, reward, terminated, truncated, info)``; ``terminated`` is always ``False``
        """
        obs, reward, terminated, truncated, info = self._gym_env.step(np.asarray(action, dtype=np.float64))
        return self._flatten(obs), float(reward), bool(terminated), bool(truncated), info

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        """Render an RGB frame (``render_mode="rgb_array"``), or ``None`` without a render mode.

        :return: ``uint8 [height, width, 3]``
        """
        if self.render_mode is None:
            return None
        try:
            return self.dm_env.physics.render(**self._gym_env.render_kwargs)
        except Exception as exc:  # no usable OpenGL backend
            backend = os.environ.get("MUJOCO_GL")
            note = _render_backend.RENDER_BACKEND_NOTE or (
                f"MUJOCO_GL={backend!r}" if backend is not None else "MUJOCO_GL unset"
            )
            raise RenderError(
                f"MuJoCo rendering failed ({type(exc).__name__}: {exc}; {note}). Headless rendering needs an "
                "OpenGL backend selected before dm_control is imported: MUJOCO_GL=egl (Debian/Ubuntu: libegl1 "
                "+ Mesa, or the NVIDIA driver) or MUJOCO_GL=osmesa (libosmesa6); with a display, MUJOCO_GL=glfw"
            ) from exc

    def close(self) -> None:
        """Free the physics."""
        self._gym_env.close()
