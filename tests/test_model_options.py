"""The model options are defined once (ModelOptions) and everything reads that definition; from_zoo merges."""

from __future__ import annotations

import ast
import dataclasses
import inspect
import re
from pathlib import Path

import pytest

import sb3_uduc
from sb3_uduc.hyperparams import HYPERPARAMETERS, HyperparameterError
from sb3_uduc.hyperparams.model_options import (
    LEARNER_OPTIONS,
    ModelOptions,
    model_option_defaults,
    options_markdown,
)
from sb3_uduc.learners import get_learner
from sb3_uduc.learners.td3 import TD3WithModel
from sb3_uduc.sac_with_model import SACWithModel

ROOT = Path(sb3_uduc.__file__).resolve().parent
FIELDS = [f.name for f in dataclasses.fields(ModelOptions)]
LEARNERS = ["sac", "td3", "tqc", "crossq"]


def test_no_learner_source_declares_a_model_option():
    """The definition is the dataclass: no constructor repeats the block (the flat keys come from it)."""
    for name in LEARNERS:
        path = ROOT / "learners" / f"{name}.py"
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef) and node.name == "__init__":
                declared = {a.arg for a in [*node.args.args, *node.args.kwonlyargs]}
                assert "model_options" in declared, path
                assert not declared & set(FIELDS), (path, sorted(declared & set(FIELDS)))


@pytest.mark.parametrize("name", LEARNERS)
def test_signature_help_and_schema_read_the_definition(name):
    cls = get_learner(name).model_based_class()
    params = inspect.signature(cls).parameters
    for f in dataclasses.fields(ModelOptions):
        assert params[f.name].default == f.default and params[f.name].kind is inspect.Parameter.KEYWORD_ONLY
        assert HYPERPARAMETERS[f.name] is f.metadata["spec"], f.name
        assert cls.__doc__.count(f":param {f.name}:") == 1, f.name
        assert f.metadata["doc"].split()[0] in cls.__doc__
    for key in set(LEARNER_OPTIONS) & set(params):
        assert params[key].default == LEARNER_OPTIONS[key].default
        assert HYPERPARAMETERS[key] is LEARNER_OPTIONS[key].spec


def test_the_options_table_of_the_docs_is_made_from_the_definition():
    text = (ROOT.parent / "docs" / "learners.md").read_text()
    table = re.search(r"<!-- OPTIONS:begin -->\n(.*?)\n<!-- OPTIONS:end -->", text, re.S)
    assert table is not None
    assert table.group(1) == options_markdown(), (
        "regenerate with sb3_uduc.hyperparams.model_options.options_markdown()"
    )
    assert all(f"| `{name}` |" in table.group(1) for name in [*FIELDS, *LEARNER_OPTIONS])


def test_model_options_check_themselves_and_name_every_problem():
    assert ModelOptions().to_dict() == model_option_defaults()
    assert ModelOptions(model_lr="1e-3").model_lr == 1e-3  # the YAML's conversions
    with pytest.raises(HyperparameterError, match=r"ensemble_size=0: expected an integer >= 1.*real_ratio=2"):
        ModelOptions(ensemble_size=0, real_ratio=2)
    with pytest.raises(HyperparameterError, match="an entry for model_loss='uduc'"):
        ModelOptions(reg_coef={"nll": 0.0})
    with pytest.raises(dataclasses.FrozenInstanceError):
        ModelOptions().model_loss = "nll"  # type: ignore[misc]
    opts = ModelOptions(model_loss="nll")
    assert opts.replace(ensemble_size=3) == ModelOptions(model_loss="nll", ensemble_size=3)
    with pytest.raises(HyperparameterError, match="uduc_tau"):
        opts.replace(uduc_tau=0)


def test_model_options_object_dict_and_flat_keys_combine_in_one_order():
    tiny = {"zoo_variant": None, "policy_kwargs": {"net_arch": [8]}, "model_hidden": [8]}
    opts = ModelOptions(model_loss="nll", ensemble_size=2, model_hidden=[8])
    a = SACWithModel("Pendulum-v1", model_options=opts, zoo_variant=None, policy_kwargs={"net_arch": [8]})
    assert a.model_options == opts and a.model_loss == "nll" and a.ensemble_size == 2
    b = SACWithModel("Pendulum-v1", model_options=opts, ensemble_size=3, **{**tiny, "model_hidden": [8]})
    assert b.ensemble_size == 3 and b.model_loss == "nll"  # flat keywords override the object
    c = SACWithModel("Pendulum-v1", model_options={"ensemble_size": 2}, **tiny)
    assert c.ensemble_size == 2 and c.model_loss == "uduc"  # a dict is some options, the rest default
    with pytest.raises(HyperparameterError, match="not model options: 'batch_size'"):
        SACWithModel("Pendulum-v1", model_options={"batch_size": 2}, **tiny)


def test_from_zoo_always_merges_and_the_one_argument_call_keeps_its_meaning():
    entry = TD3WithModel("Pendulum-v1", seed=0)
    assert entry.zoo_entry == "Pendulum-v1" and entry.ensemble_size == 3
    merged = TD3WithModel.from_zoo("Pendulum-v1", learning_starts=100, ensemble_size=2)
    assert merged.zoo_entry == "Pendulum-v1" and merged.learning_starts == 100 and merged.ensemble_size == 2
    assert merged.n_timesteps == entry.n_timesteps and merged.model_train_freq == entry.model_train_freq
    # a ModelOptions is complete: it replaces the entry's model options, while the entry's SB3 ones stay
    replaced = TD3WithModel.from_zoo("Pendulum-v1", model_options=ModelOptions(model_hidden=[8]))
    assert replaced.ensemble_size == 5 and replaced.learning_starts == entry.learning_starts
    with pytest.warns(UserWarning, match=r"does not use the zoo entry 'Pendulum-v1'.*from_zoo"):
        off = TD3WithModel("Pendulum-v1", learning_starts=100)
    assert off.zoo_entry is None and off.ensemble_size == 5
    with pytest.raises(KeyError, match="gpu"):
        TD3WithModel.from_zoo("Pendulum-v1", variant="gpu")


def test_saved_learner_keeps_its_model_options(tmp_path):
    model = SACWithModel(
        "Pendulum-v1",
        zoo_variant=None,
        model_loss="fdiv",
        ensemble_size=2,
        model_hidden=[8],
        policy_kwargs={"net_arch": [8]},
    )
    model.save(tmp_path / "m.zip")
    loaded = SACWithModel.load(tmp_path / "m.zip")
    assert loaded.model_options == model.model_options and "model_options" not in vars(loaded)
