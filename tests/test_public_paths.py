"""The import paths of the split modules keep working: the names users import from the old module paths, the
``class_path`` strings that sweeps record on disk and the dotted class paths that old pickles hold."""

from __future__ import annotations

import importlib
import importlib.util
import pickle

import pytest

import sb3_uduc

#: Old module path -> its public names, each with the module that defines it now.
PUBLIC_NAMES: dict[str, dict[str, str]] = {
    "sb3_uduc.fast_sac": {
        "FastSAC": "sb3_uduc.fast_sac.fast_sac",
        "fast_sac_train": "sb3_uduc.fast_sac.update",
        "supports_fast_update": "sb3_uduc.fast_sac.support",
        "use_fast_update": "sb3_uduc.fast_sac.support",
        "use_fused_adam": "sb3_uduc.fast_sac.adam",
    },
    "sb3_uduc.hyperparams": {
        "HYPERPARAMETERS": "sb3_uduc.hyperparams.schema",
        "validate_hyperparams": "sb3_uduc.hyperparams.schema",
        "HyperparameterError": "sb3_uduc.hyperparams.problems",
        "Problem": "sb3_uduc.hyperparams.problems",
        "HyperparameterSpec": "sb3_uduc.hyperparams.spec",
        "Checker": "sb3_uduc.hyperparams.spec",
    },
    "sb3_uduc.train": {
        "ALGOS": "sb3_uduc.train.arguments",
        "DefaultsHelpFormatter": "sb3_uduc.train.arguments",
        "build_parser": "sb3_uduc.train.arguments",
        "check_args": "sb3_uduc.train.arguments",
        "parse_hyperparams": "sb3_uduc.train.arguments",
        "resolve_hyperparams": "sb3_uduc.train.settings",
        "CHECKPOINT_BUFFER": "sb3_uduc.train.run_folders",
        "CHECKPOINT_ZIP": "sb3_uduc.train.run_folders",
        "RunCheckpoint": "sb3_uduc.train.run_folders",
        "new_run_dir": "sb3_uduc.train.run_folders",
        "EVAL_SEED_OFFSET": "sb3_uduc.train.driver",
        "TrainConfigError": "sb3_uduc.train.driver",
        "main": "sb3_uduc.train.driver",
        "run": "sb3_uduc.train.driver",
    },
    "sb3_uduc.envs.specs": {
        **dict.fromkeys(
            ["EnvSpecError", "EnvSpecTypeError", "OutOfTestRangeWarning", "close_matches", "did_you_mean"],
            "sb3_uduc.envs.specs.errors",
        ),
        "require_real": "sb3_uduc.envs.specs.errors",
        **dict.fromkeys(
            ["NAMESPACE", "VERSION", "GRID_SIZE", "RANGE_CONVENTIONS", "DEFAULT_RANGE_CONVENTION"],
            "sb3_uduc.envs.specs.task_spec",
        ),
        "ParamSpec": "sb3_uduc.envs.specs.task_spec",
        "TaskSpec": "sb3_uduc.envs.specs.task_spec",
        **dict.fromkeys(
            ["TASKS", "TASK_ALIASES", "get_task", "suite_names", "suggest_tasks"], "sb3_uduc.envs.specs.tasks"
        ),
        **dict.fromkeys(
            ["SIGNIFICANT_DIGITS", "format_value", "canonical_value", "format_env_id", "is_uduc_id"],
            "sb3_uduc.envs.specs.env_ids",
        ),
        "parse_env_id": "sb3_uduc.envs.specs.env_ids",
        "all_grid_ids": "sb3_uduc.envs.specs.env_ids",
    },
    "sb3_uduc.envs.randomized": {
        "DEFAULT_RESOLUTION": "sb3_uduc.envs.randomized.ranges",
        "DISTRIBUTIONS": "sb3_uduc.envs.randomized.ranges",
        "RandomRange": "sb3_uduc.envs.randomized.ranges",
        "parse_randomize": "sb3_uduc.envs.randomized.ranges",
        "DEFAULT_CACHE_SIZE": "sb3_uduc.envs.randomized.patch_cache",
        "PATCH_CACHE": "sb3_uduc.envs.randomized.patch_cache",
        "ModelPatchCache": "sb3_uduc.envs.randomized.patch_cache",
        "model_arrays": "sb3_uduc.envs.randomized.model_patching",
        "model_structs": "sb3_uduc.envs.randomized.model_patching",
        "RandomizedEnv": "sb3_uduc.envs.randomized.randomized_env",
    },
    "sb3_uduc.model_env": {
        "ModelEnv": "sb3_uduc.model_env.model_env",
        "PredictionBounds": "sb3_uduc.model_env.bounds",
        "RolloutBatch": "sb3_uduc.model_env.rollout_batch",
        **dict.fromkeys(["PolicyFn", "RewardFn", "TerminationFn"], "sb3_uduc.model_env.model_env"),
    },
}


@pytest.mark.parametrize("old", sorted(PUBLIC_NAMES))
def test_old_module_paths_export_the_same_objects(old: str) -> None:
    module = importlib.import_module(old)
    for name, home in PUBLIC_NAMES[old].items():
        assert getattr(module, name) is getattr(importlib.import_module(home), name), f"{old}.{name}"
    assert set(module.__all__) <= set(PUBLIC_NAMES[old])


def test_top_level_names_and_recorded_class_paths_resolve() -> None:
    from sb3_uduc.envs import make_env, parse_env_id
    from sb3_uduc.fast_sac.fast_sac import FastSAC
    from sb3_uduc.model_env.model_env import ModelEnv

    assert sb3_uduc.FastSAC is FastSAC and sb3_uduc.ModelEnv is ModelEnv
    assert sb3_uduc.make_env is make_env and sb3_uduc.parse_env_id is parse_env_id
    for class_path in ("sb3_uduc.fast_sac:FastSAC", "sb3_uduc.learners.sac:SACWithModel"):
        module, name = class_path.split(":")
        assert getattr(sb3_uduc, name) is getattr(importlib.import_module(module), name)


def test_pickles_naming_the_old_module_paths_load() -> None:
    for old, names in PUBLIC_NAMES.items():
        for name, home in names.items():
            obj = getattr(importlib.import_module(home), name)
            if isinstance(obj, type):  # a pickle of the class as the old module named it (GLOBAL opcode)
                assert pickle.loads(f"c{old}\n{name}\n.".encode()) is obj


def test_python_m_sb3_uduc_train_still_runs() -> None:
    assert importlib.util.find_spec("sb3_uduc.train.__main__") is not None
