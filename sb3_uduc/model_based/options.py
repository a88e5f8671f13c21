"""The model options in every ``XWithModel`` learner's constructor: signature, docstring, argument handling.

Each option is defined once, in :class:`~sb3_uduc.hyperparams.model_options.ModelOptions` (name, type, default,
check, description); this module reads that definition:

* :func:`records_passed_arguments`: the constructors declare SB3's arguments, ``model_options`` and their own
  few options, and take the flat model options through ``**kwargs``; the decorator gives ``__init__`` the full
  signature (:func:`with_flat_model_options`: ``help()``, ``inspect.signature`` and interactive completion show
  every option with its default) and records which arguments the caller actually passed, because the zoo-config
  defaults apply only when nothing but :data:`NEUTRAL_KWARGS` was passed;
* :func:`compose_docstring`: the ``:param:`` lines of every argument (:data:`MODEL_OPTION_DOCS`);
* :data:`COMMON_MODEL_DEFAULTS`, :data:`LEARNER_OPTION_DEFAULTS`: the defaults, derived from the definition;
* :class:`UnknownOptionError`: a misspelt option gets one error with a suggestion (``'model_los' (did you mean
  'model_loss'?)``) instead of Python's bare ``TypeError``.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import re
from collections.abc import Callable, Mapping, Sequence
from typing import Any, TypeVar

from sb3_uduc.hyperparams.model_options import (
    LEARNER_OPTIONS,
    ModelOptions,
    model_option_defaults,
    model_option_docs,
)

__all__ = [
    "COMMON_MODEL_DEFAULTS",
    "LEARNER_OPTION_DEFAULTS",
    "MODEL_OPTION_DOCS",
    "NEUTRAL_KWARGS",
    "ZOO_OPTIONS",
    "ModelOptions",
    "UnknownOptionError",
    "compose_docstring",
    "declared_signature",
    "learner_model_defaults",
    "records_passed_arguments",
]


class UnknownOptionError(TypeError, ValueError):
    """An unknown keyword argument (the message lists the valid ones); both a ``TypeError`` and a ``ValueError``."""


#: Model-side keyword arguments every model-based learner takes, and their defaults: the fields of
#: :class:`~sb3_uduc.hyperparams.model_options.ModelOptions` (derived, kept for existing imports).
COMMON_MODEL_DEFAULTS: dict[str, Any] = model_option_defaults()

#: Options only some learners take (:data:`~sb3_uduc.hyperparams.model_options.LEARNER_OPTIONS`) and their
#: defaults.
LEARNER_OPTION_DEFAULTS: dict[str, Any] = {k: o.default for k, o in LEARNER_OPTIONS.items()}

#: Keyword arguments that do not change the algorithm: passing only these still applies zoo defaults.
NEUTRAL_KWARGS = frozenset({"verbose", "seed", "device", "tensorboard_log", "stats_window_size"})

#: Options that select the zoo-config defaults (not stored as hyperparameters).
ZOO_OPTIONS = ("zoo_variant", "zoo_conf")

#: The description of every model option (``:param:`` text, reST): the definitions' own, and those of the
#: constructor's wrapper arguments; :func:`compose_docstring` puts them into each learner's docstring.
MODEL_OPTION_DOCS: dict[str, str] = {
    **model_option_docs(),
    "model_options": "all model options at once: a :class:`~sb3_uduc.hyperparams.model_options.ModelOptions` "
    "(complete: it replaces the defaults and the zoo entry's model options) or a dict of some of them (as the "
    "flat keywords); flat keywords override it",
    "zoo_variant": '``"auto"`` (default: when nothing but ``verbose``/``seed``/``device``/``tensorboard_log``/'
    "``stats_window_size`` is passed and the env ID has an entry in the learner's bundled zoo config, that "
    "entry supplies the defaults; with other arguments it is not used, and a warning says so), ``None`` "
    '(never use zoo defaults), or an entry variant (``"paper"``, ``"cpu"``) whose values become the defaults '
    "(explicit arguments still override; the same as :meth:`from_zoo`)",
    "zoo_conf": "zoo YAML file to read instead of the learner's bundled one",
    "kwargs": "the model options as flat keywords (above); anything else raises "
    ":class:`~sb3_uduc.model_based.UnknownOptionError` naming the closest valid option",
}

_WRAP = 104


def learner_model_defaults(*extras: str) -> dict[str, Any]:
    """A learner's model options: :data:`COMMON_MODEL_DEFAULTS` with ``extras`` (from
    :data:`LEARNER_OPTION_DEFAULTS`) before ``n_threads``.

    :param extras: learner-specific option names
    :return: ``{option: default}`` in the learner's signature order
    """
    unknown = [e for e in extras if e not in LEARNER_OPTION_DEFAULTS]
    if unknown:
        raise ValueError(f"unknown learner option(s) {unknown}; valid: {', '.join(LEARNER_OPTION_DEFAULTS)}")
    common = list(COMMON_MODEL_DEFAULTS.items())
    cut = [k for k, _ in common].index("n_threads")
    return dict(common[:cut] + [(e, LEARNER_OPTION_DEFAULTS[e]) for e in extras] + common[cut:])


F = TypeVar("F", bound=Callable[..., None])

#: The model options that the signatures list after the learner-specific ones (their place before the change
#: that made ``model_options`` the one definition; the docstrings keep this order).
_LAST_OPTIONS = ("n_threads", "n_timesteps")


def with_flat_model_options(signature: inspect.Signature) -> inspect.Signature:
    """A learner's signature with the flat model options shown where it declares ``model_options``.

    The constructors declare ``model_options`` and take the flat keys through ``**kwargs`` (each option is
    defined once, in :class:`~sb3_uduc.hyperparams.model_options.ModelOptions`); ``help()``,
    ``inspect.signature`` and interactive completion read this signature, with every option's default and type.

    :param signature: the ``__init__``'s own signature
    :return: the signature with the options as keyword-only parameters (unchanged without ``model_options``)
    """
    params = list(signature.parameters.values())
    names = [p.name for p in params]
    if "model_options" not in names:
        return signature
    flat = [
        inspect.Parameter(f.name, inspect.Parameter.KEYWORD_ONLY, default=f.default, annotation=f.type)
        for f in dataclasses.fields(ModelOptions)
    ]
    first = [p for p in flat if p.name not in _LAST_OPTIONS]
    last = [p for p in flat if p.name in _LAST_OPTIONS]
    at = names.index("model_options") + 1
    cut = next(
        (i for i, n in enumerate(names) if n in ("zoo_variant", "zoo_conf", "_init_setup_model")), len(params)
    )
    if params[-1].kind is inspect.Parameter.VAR_KEYWORD:
        cut = min(cut, len(params) - 1)
    return signature.replace(parameters=[*params[:at], *first, *params[at:cut], *last, *params[cut:]])


def records_passed_arguments(init: F) -> F:
    """Decorate an ``__init__`` so that it can tell which arguments its caller passed.

    During the call, ``self.__dict__["_passed_arguments"]`` holds the names passed (positionally, by keyword
    or through ``**kwargs``); it is removed afterwards, so it is never saved. When a subclass's decorated
    ``__init__`` calls this one, the outermost call's names count.

    :param init: the ``__init__`` to wrap (``inspect.signature`` and ``help()`` still show its signature)
    :return: the wrapped ``__init__``
    """
    signature = with_flat_model_options(inspect.signature(init))
    var_keyword = next(
        (p.name for p in signature.parameters.values() if p.kind is inspect.Parameter.VAR_KEYWORD), None
    )

    @functools.wraps(init)
    def wrapper(self: Any, *args: Any, **kwargs: Any) -> None:
        outer = "_passed_arguments" not in self.__dict__
        if outer:
            arguments = signature.bind(self, *args, **kwargs).arguments
            names = set(arguments) - {next(iter(signature.parameters))}
            if var_keyword is not None:
                names.discard(var_keyword)
                names.update(arguments.get(var_keyword, {}))
            self.__dict__["_passed_arguments"] = frozenset(names)
        try:
            init(self, *args, **kwargs)
        finally:
            if outer:
                self.__dict__.pop("_passed_arguments", None)

    wrapper.__signature__ = signature  # type: ignore[attr-defined]
    wrapper._records_passed_arguments = True  # type: ignore[attr-defined]
    return wrapper  # type: ignore[return-value]


def declared_signature(cls: type) -> inspect.Signature:
    """The signature of the nearest ``__init__`` in ``cls``'s MRO decorated with :func:`records_passed_arguments`.

    A subclass that forwards ``*args, **kwargs`` keeps its learner's options this way.

    :param cls: a model-based learner class (or a subclass)
    :return: the signature
    """
    for klass in cls.__mro__:
        init = vars(klass).get("__init__")
        if init is not None and getattr(init, "_records_passed_arguments", False):
            return inspect.signature(init)
    return inspect.signature(cls.__init__)  # type: ignore[misc]


def _param_lines(name: str, text: str, indent: str) -> list[str]:
    words = f":param {name}: {text}".split(" ")
    lines, line = [], indent
    for word in words:
        if len(line) + len(word) + 1 > _WRAP and line.strip():
            lines.append(line.rstrip())
            line = indent + "    "
        line += word + " "
    lines.append(line.rstrip())
    return lines


def base_param_docs(base: type) -> dict[str, str]:
    """The ``:param name: text`` entries of a class docstring (SB3's style), continuation lines joined.

    :param base: e.g. :class:`stable_baselines3.TD3`
    :return: ``{name: text}``
    """
    out: dict[str, str] = {}
    current: str | None = None
    for raw in inspect.cleandoc(base.__doc__ or "").splitlines():
        match = re.match(r":param (\w+):\s*(.*)", raw.strip())
        if match:
            current = match.group(1)
            out[current] = match.group(2)
        elif current is not None and raw.strip() and not raw.strip().startswith(":"):
            out[current] += " " + raw.strip()
        else:
            current = None
    return out


def compose_docstring(cls: type, base: type, base_names: Sequence[str], model_names: Sequence[str]) -> str:
    """``cls.__doc__`` with the ``:param:`` lines of every constructor argument appended, in signature order.

    The base algorithm's arguments are described by its own docstring (SB3 / sb3-contrib), the model options
    by :data:`MODEL_OPTION_DOCS`; a ``:param:`` line already in ``cls.__doc__`` is kept and not repeated.

    :param cls: the model-based learner
    :param base: the algorithm it extends
    :param base_names: the base algorithm's keyword arguments (without ``policy``/``env``)
    :param model_names: the model options, then ``zoo_variant``, ``zoo_conf``
    :return: the docstring
    """
    doc = inspect.cleandoc(cls.__doc__ or "")
    own = set(re.findall(r":param (\w+):", doc))
    base_docs = base_param_docs(base)
    lines = [doc, ""]
    for name in dict.fromkeys([*base_names, "model_options", *model_names, "kwargs"]):
        if name in own:
            continue
        text = MODEL_OPTION_DOCS.get(name) or base_docs.get(name) or f"see :class:`{base.__qualname__}`"
        if name in base_names and name not in MODEL_OPTION_DOCS:
            text += f" ({base.__name__}'s argument)"
        lines.extend(_param_lines(name, text, ""))
    return "\n".join(lines)


def describe_valid(unknown: Sequence[str], valid: Sequence[str]) -> str:
    """``'lr' (did you mean 'model_lr'?)``: see :func:`sb3_uduc.config.describe_unknown`.

    :param unknown: the unknown names
    :param valid: the valid names
    :return: the description
    """
    from sb3_uduc.config import describe_unknown

    return describe_unknown(list(unknown), list(valid))


def passed_arguments(
    obj: Any, arguments: Mapping[str, Any], extra: Mapping[str, Any]
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Split a constructor's ``locals()`` into what the caller passed and the signature defaults.

    :param obj: the instance being built (its ``_passed_arguments``, see :func:`records_passed_arguments`)
    :param arguments: ``locals()`` of the constructor
    :param extra: its ``**kwargs``
    :return: ``(passed, all)``: the passed arguments (``**kwargs`` included), and every named argument
    """
    named = {k: v for k, v in arguments.items() if k not in ("self", "kwargs", "__class__")}
    passed_names = obj.__dict__.get("_passed_arguments", frozenset(named))
    passed = {k: v for k, v in named.items() if k in passed_names}
    return {**passed, **extra}, named
