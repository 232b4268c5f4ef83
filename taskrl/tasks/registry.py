"""One env-name syntax for every env: ``Name[:key=value,key=value]``.

``Name`` is a registered task family (:data:`taskrl.registry.TASK_FAMILIES`: ``PointReacher``,
``SnakeGather``, ``ML10`` ...) or any gymnasium id (``Hopper-v5``). Options after ``:`` are
keyword arguments of the family's constructor, parsed by its type hints (``int``, ``float``,
``bool`` as true/false/1/0, ``str``, ``X | None`` with ``none``); one bare value sets the first
argument (``CueRecall:10``). Gymnasium ids take ``gymnasium.make`` keywords the same way
(``Hopper-v5:max_episode_steps=200``), gymnasium-robotics' ids included (imported on first
use), and an env of the user's own package in gymnasium's ``module:EnvId`` form, imported
before it is made (``my_pkg.envs:MyEnv-v0``, with options after a second colon:
``my_pkg.envs:MyEnv-v0:max_episode_steps=200``; the id must end in a version, ``-vN``).
An unknown name or option is a one-line error with the closest names.

* :func:`make_env` — the env a trainer steps (PPO, HiPPO, V-MPO): a relabelable family
  becomes a :class:`~taskrl.tasks.conditioned.TaskConditionedEnv` (z ~ T per episode, z
  appended to the observation), so point families run under PPO and V-MPO too; a gymnasium
  env with ``Dict`` observations (a goal env's observation, achieved and desired goal) is
  flattened into one vector (``gymnasium.wrappers.FlattenObservation``), a ``Discrete``
  action space becomes a one-index :class:`~taskrl.tasks.discrete.DiscreteBox`
  (:class:`~taskrl.tasks.discrete.DiscreteActions`) for the categorical policies.
* :func:`make_family` — a :class:`~taskrl.tasks.base.TaskFamily` for the hindsight trainer: a
  registered family, or a gymnasium id as a one-task family
  (:class:`~taskrl.tasks.conditioned.OneTaskFamily`, relabeler ``none`` only).
"""

from __future__ import annotations

import difflib
import importlib
import importlib.util
import inspect
import re
import types
import typing
from typing import Any

import gymnasium as gym

from taskrl.errors import TaskRLError
from taskrl.registry import TASK_FAMILIES

_GYM_ID = re.compile(r"^[A-Za-z_][\w/.-]*-v\d+$")
"""A gymnasium id with its version (``MyEnv-v0``, ``ns/MyEnv-v3``)."""

ROBOTICS_ALIASES = {"FetchReach-v4": "FetchReachGoal"}
"""gymnasium-robotics ids the hindsight trainer runs as taskrl's own task family of the same
MDP (a task = the goal, the env's sparse reward recomputable under any goal)."""


def split_env_name(name: str) -> tuple[str, str]:
    """``"ML10:mode=demo"`` → ``("ML10", "mode=demo")``; gymnasium's module form keeps its
    module: ``"pkg.envs:MyEnv-v0:k=1"`` → ``("pkg.envs:MyEnv-v0", "k=1")``."""
    base, _, rest = name.partition(":")
    head, _, tail = rest.partition(":")
    if base not in TASK_FAMILIES and "=" not in head and _GYM_ID.match(head):
        return f"{base}:{head}", tail
    return base, rest


def with_env_option(name: str, key: str, value: Any) -> str:
    """``ML10:mode=demo`` + (``split``, ``test``) → ``ML10:mode=demo,split=test`` (replaces)."""
    base, rest = split_env_name(name)
    items = [x for x in rest.split(",") if x and x.partition("=")[0] != key]
    return f"{base}:{','.join([*items, f'{key}={value}'])}"


def _option_hints(factory: Any) -> dict[str, Any]:
    """Keyword parameters (with type hints) of ``factory`` and of the ``__init__`` methods its
    ``**kwargs`` reach (the classes of its MRO), in declaration order."""
    targets = [c.__init__ for c in inspect.getmro(factory) if "__init__" in vars(c)] if (
        isinstance(factory, type)) else [factory]
    out: dict[str, Any] = {}
    for fn in targets:
        if fn is object.__init__:
            continue
        try:
            hints = typing.get_type_hints(fn)
        except Exception:  # noqa: BLE001 - unresolvable annotations: take them unparsed
            hints = {}
        params = inspect.signature(fn).parameters
        for pname, p in params.items():
            if pname == "self" or p.kind in (p.VAR_KEYWORD, p.VAR_POSITIONAL):
                continue
            out.setdefault(pname, hints.get(pname, Any))
        if not any(p.kind == p.VAR_KEYWORD for p in params.values()):
            break
    return out


def _parse_option(family: str, key: str, raw: str, hint: Any) -> Any:
    """Parse one option string by its type hint, or raise a one-line error."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if type(None) in args and raw.lower() in ("none", "null"):
            return None
        # the narrowest type first: "3" is the int 3 for ``str | int``
        for arg in sorted((a for a in args if a is not type(None)), key=lambda a: a is str):
            try:
                return _parse_option(family, key, raw, arg)
            except TaskRLError:
                continue
        raise TaskRLError(f"{family} option {key}={raw!r} is not a valid {hint}")
    if origin is typing.Literal:
        if raw in [str(a) for a in args]:
            return raw
        raise TaskRLError(f"{family} option {key}={raw!r}: valid values are "
                          f"{', '.join(map(str, args))}")
    try:
        if hint is bool:
            if raw.lower() not in ("1", "true", "yes", "0", "false", "no"):
                raise ValueError(raw)
            return raw.lower() in ("1", "true", "yes")
        if hint is int:
            value = float(raw)
            if not value.is_integer():
                raise ValueError(raw)
            return int(value)
        if hint is float:
            return float(raw)
        if hint is str:
            return raw
        if hint is Any:  # no annotation: the old guess (int, float, then the string)
            for cast in (int, float):
                try:
                    return cast(raw)
                except ValueError:
                    pass
            return raw
    except ValueError:
        pass
    name = getattr(hint, "__name__", str(hint))
    raise TaskRLError(f"{family} option {key}={raw!r} is not a valid {name}")


def parse_options(family: str, text: str, factory: Any) -> dict[str, Any]:
    """The keyword arguments ``text`` (``key=value,...`` or one bare value) gives ``factory``."""
    hints = _option_hints(factory)
    out: dict[str, Any] = {}
    for item in filter(None, text.split(",")):
        key, eq, raw = item.partition("=")
        if not eq:  # a bare value: the first parameter
            if not hints:
                raise TaskRLError(f"{family} takes no options, got {item!r}")
            key, raw = next(iter(hints)), item
        if key not in hints:
            raise TaskRLError(f"{family} has no option {key!r}; valid: {', '.join(hints)}")
        out[key] = _parse_option(family, key, raw, hints[key])
    return out


def _registered_options(name: str) -> tuple[Any, dict[str, Any]]:
    """The factory of a registered family and the options ``name`` gives it, checked (types,
    names, options the factory fixes itself) without building the env."""
    base, rest = split_env_name(name)
    factory = TASK_FAMILIES.get(base).factory
    options = parse_options(base, rest, factory.target() if hasattr(factory, "target")
                            else factory)
    for key in getattr(factory, "fixed", {}):
        if key in options:
            raise TaskRLError(f"{base} fixes option {key!r}; leave it out of the env name")
    return factory, options


def _make_registered(name: str) -> Any:
    base = split_env_name(name)[0]
    factory, options = _registered_options(name)
    try:
        return factory(**options)
    except TypeError as exc:  # e.g. a required argument the name did not give
        raise TaskRLError(f"bad options for {base}: {exc}") from exc


def is_registered(name: str) -> bool:
    """Whether the part of ``name`` before ``:`` is a registered task family."""
    return split_env_name(name)[0] in TASK_FAMILIES


def _import_env_module(base: str) -> str:
    """Import what registers ``base`` (its ``module:`` part, or gymnasium-robotics for an id
    gymnasium does not know) and return the bare id."""
    module, sep, env_id = base.rpartition(":")
    if sep:
        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise TaskRLError(f"env {base!r}: cannot import {module!r} ({exc}); install the "
                              "package that registers it, or fix the module path") from None
        return env_id
    if env_id not in gym.registry and importlib.util.find_spec("gymnasium_robotics"):
        import contextlib
        import io
        import warnings

        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(
                io.StringIO()), warnings.catch_warnings():  # its import prints notices
            warnings.simplefilter("ignore")
            gym.register_envs(importlib.import_module("gymnasium_robotics"))
    return env_id


def unknown_env_message(key: str, name: str) -> str:
    """One line for an unknown env: the closest family names and gymnasium ids."""
    base = split_env_name(name)[0].rpartition(":")[2]
    pool = [*TASK_FAMILIES.names(), *gym.registry]
    close = difflib.get_close_matches(base, pool, n=4, cutoff=0.6)
    hint = f"did you mean {', '.join(close)}?" if close else (
        f"valid: {', '.join(TASK_FAMILIES.names())} or a gymnasium id such as Hopper-v5")
    return (f"{key}={name!r} is unknown; {hint} (an env of your own package: "
            "env=my_pkg.envs:MyEnv-v0)")


def make_gym(name: str) -> gym.Env:
    """``gymnasium.make`` of ``Id[:key=value,...]`` (keywords typed as ints/floats/bools)."""
    base, rest = split_env_name(name)
    env_id = _import_env_module(base)
    kwargs: dict[str, Any] = {}
    for item in filter(None, rest.split(",")):
        key, _, raw = item.partition("=")
        low = raw.lower()
        kwargs[key] = (low in ("true", "yes")) if low in ("true", "false", "yes", "no") else (
            _parse_option(base, key, raw, Any))
    if env_id not in gym.registry:
        raise TaskRLError(unknown_env_message("env", name))
    try:
        return gym.make(env_id, **kwargs)
    except Exception as exc:  # gymnasium raises several types for unknown / broken ids
        raise TaskRLError(
            f"cannot make env {name!r} ({str(exc).splitlines()[0] if str(exc) else exc!r}); "
            f"use a gymnasium id or one of {', '.join(TASK_FAMILIES.names())}"
        ) from exc


def check_env_name(name: str, key: str = "env") -> None:
    """Raise a one-line error unless ``name`` is a registered family with valid options or a
    gymnasium id (checked without building the env)."""
    base = split_env_name(name)[0]
    if base in TASK_FAMILIES:
        _registered_options(name)
        return
    if _import_env_module(base) not in gym.registry:
        raise TaskRLError(unknown_env_message(key, name))


def make_env(name: str) -> gym.Env:
    """The env a trainer steps, for any env name (module docstring)."""
    if is_registered(name):
        env = _make_registered(name)
        if TASK_FAMILIES.get(split_env_name(name)[0]).trait("relabelable", False):
            from taskrl.tasks.conditioned import TaskConditionedEnv

            return TaskConditionedEnv(env)
        return env
    env = make_gym(name)
    if isinstance(env.observation_space, gym.spaces.Dict):  # e.g. a goal env's obs + goals
        env = gym.wrappers.FlattenObservation(env)
    if isinstance(env.action_space, gym.spaces.Discrete):  # PPO / V-MPO categorical policies
        from taskrl.tasks.discrete import DiscreteActions

        env = DiscreteActions(env)
    return env


def family_alias(name: str) -> str:
    """``name`` with a :data:`ROBOTICS_ALIASES` id replaced by its family (options kept)."""
    base, rest = split_env_name(name)
    if base in ROBOTICS_ALIASES:
        return ROBOTICS_ALIASES[base] + (f":{rest}" if rest else "")
    return name


def make_family(name: str) -> Any:
    """A :class:`~taskrl.tasks.base.TaskFamily` for the hindsight trainer (module docstring);
    a gymnasium-robotics id of :data:`ROBOTICS_ALIASES` is its taskrl family (``FetchReach-v4``
    → ``FetchReachGoal``, options passed on)."""
    name = family_alias(name)
    if is_registered(name):
        base = split_env_name(name)[0]
        if not TASK_FAMILIES.get(base).trait("relabelable", False):
            valid = [e.name for e in TASK_FAMILIES.entries() if e.trait("relabelable")]
            raise TaskRLError(f"{base} has no batched task reward, so the hindsight trainer "
                              f"cannot use it; use one of {', '.join(valid)} or a gymnasium id")
        return _make_registered(name)
    from taskrl.tasks.conditioned import OneTaskFamily

    return OneTaskFamily(make_gym(name), name)


def relabelable(name: str) -> bool:
    """Whether ``name`` is a family whose reward can be recomputed under another task."""
    name = family_alias(name)
    return is_registered(name) and bool(
        TASK_FAMILIES.get(split_env_name(name)[0]).trait("relabelable", False))
