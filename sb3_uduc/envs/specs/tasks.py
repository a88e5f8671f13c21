"""The task table of the suite (paper Table 1): :data:`TASKS`, their aliases and the lookup of a task by name."""

from __future__ import annotations

from sb3_uduc.envs.specs.errors import EnvSpecError, close_matches, did_you_mean
from sb3_uduc.envs.specs.task_spec import NAMESPACE, VERSION, ParamSpec, TaskSpec

__all__ = ["TASKS", "TASK_ALIASES", "get_task", "suggest_tasks", "suite_names", "valid_tasks_text"]


def _walker_params() -> dict[str, ParamSpec]:
    return {
        "thigh_length": ParamSpec(
            "thigh_length", "thigh", 0.225, (0.1, 0.7), unit="m",
            description="half-length of both thigh capsules (legs re-attached at -(0.25 + 2L))",
        ),
        "torso_length": ParamSpec(
            "torso_length", "torso", 0.3, (0.1, 0.7), unit="m",
            description="half-length of the torso capsule (thighs re-attached at z = -L)",
        ),
        "joint_damping": ParamSpec(
            "joint_damping", "damping", 0.1, (0.1, 10.0), positive=False, unit="N m s/rad",
            description="default joint damping (the 6 hinge joints; root joints keep 0)",
        ),
        "contact_friction": ParamSpec(
            "contact_friction", "friction", 0.7, (0.01, 2.0), positive=False,
            description="sliding friction of the default geom class and of the floor",
        ),
    }  # fmt: skip


def _humanoid_params() -> dict[str, ParamSpec]:
    return {
        "head_size": ParamSpec(
            "head_size", "head", 0.09, (0.01, 0.19), unit="m", description="radius of the head sphere"
        ),
        "contact_friction": ParamSpec(
            "contact_friction", "friction", 1.0, (0.01, 2.5), positive=False, rwrl_range=(0.05, 1.2),
            description="sliding friction of the 'body' geom class and of the floor "
            "(nominal 1.0 = stock effective body-floor friction, max(0.7, 1.0))",
        ),
        "joint_damping": ParamSpec(
            "joint_damping", "damping", 0.2, (0.05, 1.2), positive=False, rwrl_range=(0.01, 2.5),
            unit="N m s/rad",
            description="damping of the 'body' joint class (knees, ankles, shoulders, elbows; "
            "abdomen and hips keep their 'big_joint' damping 5)",
        ),
    }  # fmt: skip


def _cartpole_params() -> dict[str, ParamSpec]:
    return {
        "pole_mass": ParamSpec("pole_mass", "mass", 0.1, (0.05, 10.0), unit="kg", description="pole mass"),
        "pole_length": ParamSpec(
            "pole_length", "length", 1.0, (0.3, 3.0), unit="m", description="FULL pole length"
        ),
    }


def _make_tasks() -> dict[str, TaskSpec]:
    walker = _walker_params()
    tasks = [
        TaskSpec("WalkerStand", f"{NAMESPACE}/WalkerStand-{VERSION}", "walker", "stand", 24, 6, 1000, 1000.0, walker),
        TaskSpec("WalkerWalk", f"{NAMESPACE}/WalkerWalk-{VERSION}", "walker", "walk", 24, 6, 1000, 1000.0, dict(walker)),
        TaskSpec(
            "HumanoidWalk", f"{NAMESPACE}/HumanoidWalk-{VERSION}", "humanoid", "walk", 67, 21, 1000, 1000.0,
            _humanoid_params(),
        ),
        TaskSpec(
            "CartpoleBalance", f"{NAMESPACE}/CartpoleBalance-{VERSION}", "cartpole", "balance", 4, 1, 100, 100.0,
            _cartpole_params(), entry_point="sb3_uduc.envs.cartpole:CartpoleBalanceEnv",
        ),
    ]  # fmt: skip
    return {t.name: t for t in tasks}


#: Base name -> :class:`TaskSpec`.
TASKS: dict[str, TaskSpec] = _make_tasks()

#: Snake-case alias (for CLIs) -> base name, e.g. ``"walker_stand" -> "WalkerStand"``.
TASK_ALIASES: dict[str, str] = {t.alias: t.name for t in TASKS.values()}


def valid_tasks_text() -> str:
    """The list of valid tasks, for error messages.

    :return: ``"valid tasks: UDUC/WalkerStand-v0 (alias 'walker_stand'), ..."``
    """
    return "valid tasks: " + ", ".join(f"{t.base_id} (alias '{t.alias}')" for t in TASKS.values())


def get_task(task: str | TaskSpec) -> TaskSpec:
    """Resolve a task given as a :class:`TaskSpec`, base name, snake-case alias or base ID.

    :param task: e.g. ``"WalkerStand"``, ``"walker_stand"``, ``"UDUC/WalkerStand-v0"``
    :return: the :class:`TaskSpec`
    """
    if isinstance(task, TaskSpec):
        return task
    if isinstance(task, str):
        if task in TASKS:
            return TASKS[task]
        if task in TASK_ALIASES:
            return TASKS[TASK_ALIASES[task]]
        for t in TASKS.values():
            if task == t.base_id:
                return t
    hint = did_you_mean(suggest_tasks(task)) if isinstance(task, str) else ""
    raise EnvSpecError(f"Unknown task {task!r}{hint}; {valid_tasks_text()}")


def suite_names() -> list[str]:
    """Every name that resolves to a task: base IDs, base names and snake-case aliases.

    :return: e.g. ``["UDUC/WalkerStand-v0", "WalkerStand", "walker_stand", ...]``
    """
    return [n for t in TASKS.values() for n in (t.base_id, t.name, t.alias)]


def suggest_tasks(name: str, n: int = 3, cutoff: float = 0.7) -> list[str]:
    """Suite names close to a mistyped task name or ID, at most one per task, best first.

    :param name: e.g. ``"walker_stnd"``
    :param n: at most this many suggestions
    :param cutoff: minimum similarity (see :func:`close_matches`)
    :return: e.g. ``["walker_stand"]`` (the closest spelling of each task: base ID, name or alias)
    """
    seen: set[str] = set()
    out: list[str] = []
    for match in close_matches(name, suite_names(), n=3 * len(TASKS), cutoff=cutoff):
        task = get_task(match).name
        if task not in seen:
            seen.add(task)
            out.append(match)
    return out[:n]
