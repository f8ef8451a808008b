"""Making a scenario's highway-env environment (``[highway] env``): the id checked against
gymnasium's registry, the config it is made with, and ``gymnasium.make`` with errors a user can
act on. An unknown id is refused naming the registered ones closest to it; an environment that
imports an optional package of its own which is not installed (highway-env 1.12.2's
``random-road-v0`` imports ``noise`` to generate its road) is refused naming the package.
"""

from __future__ import annotations

import difflib
import warnings
from typing import Any

import gymnasium
from gymnasium.envs.registration import load_env_creator
from gymnasium.error import DependencyNotInstalled

from postcrash.errors import InputError
from postcrash.highway.defaults import BASE_ENV, ENV_ID, HIGHWAY_CONFIG
from postcrash.scenario.highway import HIGHWAY_ENV_KEYS, HighwaySection

# Offered when no registered name is close to a mistyped one.
WELL_KNOWN = ("highway-fast-v0", "highway-v0", "merge-v0", "roundabout-v0", "intersection-v0",
              "racetrack-v0")


def env_problem(env_id: str) -> str | None:
    """Why ``env_id`` cannot be a [highway] env, as the "expected ..." of an error; None if it
    is a highway-env environment registered with gymnasium."""
    _register()
    if env_id not in gymnasium.registry:
        return f"an environment registered with gymnasium; {_closest(env_id)}"
    if env_id == ENV_ID:
        return (f"a highway-env environment ({ENV_ID} is postcrash's own wrapper on "
                f"{BASE_ENV!r}: env = {BASE_ENV!r} is the same environment)")
    try:
        creator = _creator(env_id)
    except (ImportError, DependencyNotInstalled) as e:
        return (f"an environment whose module imports ({gymnasium.spec(env_id).entry_point}: "
                f"{e})")
    if not _is_highway_env(creator):
        name = getattr(creator, "__qualname__", repr(creator))
        return f"a highway-env environment ({env_id!r} makes {name}, not one)"
    return None


def _closest(env_id: str) -> str:
    names = _highway_env_ids()
    by_case = {name.lower(): name for name in names}
    close = [by_case[n] for n in difflib.get_close_matches(env_id.lower(), list(by_case), n=3)]
    if close:
        return "the closest: " + ", ".join(repr(n) for n in close)
    known = [n for n in WELL_KNOWN if n in names] or names[:5]
    return "none is close to it; highway-env's include " + ", ".join(repr(n) for n in known)


def _highway_env_ids() -> list[str]:
    """The registered environments that are highway-env's (told from their entry points, so
    that no other package's environment is imported to find them)."""
    _register()
    return [k for k, spec in gymnasium.registry.items()
            if (isinstance(spec.entry_point, str) and spec.entry_point.startswith("highway_env"))
            or _is_highway_env(spec.entry_point)]


def _register() -> None:
    import highway_env  # noqa: F401  (registers its environments with gymnasium)


def _is_highway_env(creator: Any) -> bool:
    from highway_env.envs.common.abstract import AbstractEnv

    return isinstance(creator, type) and issubclass(creator, AbstractEnv)


def _creator(env_id: str):
    _register()
    entry_point = gymnasium.spec(env_id).entry_point
    return load_env_creator(entry_point) if isinstance(entry_point, str) else entry_point


def env_config(hw: HighwaySection, overrides: dict | None = None) -> dict:
    """The config a section's environment is made with: postcrash's highway's for the default
    environment, the [highway] keys the environment's config has, its ``config`` table,
    ``overrides``."""
    config = dict(HIGHWAY_CONFIG) if hw.env == BASE_ENV else {}
    keys = set(_creator(hw.env).default_config())
    config.update({k: getattr(hw, k) for k in HIGHWAY_ENV_KEYS
                   if getattr(hw, k) is not None and k in keys})
    return {**config, **hw.config, **(overrides or {})}


def config_in_effect(hw: HighwaySection) -> dict:
    """The whole config of the environment ``env_config`` makes: its own defaults under it
    (what highway-env's ``AbstractEnv.configure`` does)."""
    return {**_creator(hw.env).default_config(), **env_config(hw)}


def several_egos(config: dict) -> bool:
    """Whether an environment of this config has several controlled vehicles."""
    action = config.get("action") or {}
    return action.get("type") == "MultiAgentAction" or config.get("controlled_vehicles", 1) != 1


def make(env_id: str, source: str, **kwargs: Any) -> gymnasium.Env:
    """``gymnasium.make(env_id, **kwargs)``; an id that is not a highway-env environment, or
    a package the environment imports and that is not installed, raises InputError naming
    ``highway.env`` (``source``: the scenario, for the message)."""
    problem = env_problem(env_id)
    if problem is not None:
        raise InputError(f"{source}: highway.env = {env_id!r}: expected {problem}")
    restore_behaviour()
    with warnings.catch_warnings():
        # "roundabout-v0 is out of date": the scenario names the version it means.
        warnings.filterwarnings("ignore", message=".*is out of date", category=DeprecationWarning)
        try:
            return gymnasium.make(env_id, **kwargs)
        except (ImportError, DependencyNotInstalled) as e:
            refusal = missing_package_error(f"{source}: highway.env = {env_id!r}", env_id, e)
            if refusal is None:
                raise
            raise refusal from e


_BEHAVIOUR: dict[type, dict[str, float]] = {}


def restore_behaviour() -> None:
    """The traffic's driver models as highway-env defines them. An environment may set them on
    the class at its reset (intersection-v0: ``IDMVehicle.DISTANCE_WANTED = 7`` and its comfort
    accelerations), and they would stay so for every environment made after it in the process
    (a batch worker's next run): each make starts from the values first seen."""
    from highway_env.vehicle import behavior

    classes = [c for c in vars(behavior).values()
               if isinstance(c, type) and c.__module__ == behavior.__name__]
    for cls in classes:
        numbers = {k: v for k, v in vars(cls).items()
                   if k.isupper() and isinstance(v, int | float) and not isinstance(v, bool)}
        first = _BEHAVIOUR.setdefault(cls, numbers)
        for name in set(numbers) - set(first):
            delattr(cls, name)
        for name, value in first.items():
            setattr(cls, name, value)


def missing_package_error(where: str, env_id: str,
                          error: BaseException) -> InputError | None:
    """The InputError for an environment whose making or reset failed on a package of its own
    that is not installed (``error`` a ModuleNotFoundError, or gymnasium's
    DependencyNotInstalled raised from one); None if ``error`` is something else."""
    package = missing_module(error)
    if package is None:
        return None
    hint = f" (highway-env says: {error})" if isinstance(error, DependencyNotInstalled) else ""
    return InputError(f"{where}: expected the package {package!r} installed (pip install "
                      f"{package}): {env_id} imports it and it is not installed{hint}")


def missing_module(error: BaseException | None) -> str | None:
    """The top-level module a ModuleNotFoundError in ``error``'s chain of causes names."""
    seen: set[int] = set()
    while error is not None and id(error) not in seen:
        seen.add(id(error))
        if isinstance(error, ModuleNotFoundError) and error.name:
            return error.name.partition(".")[0]
        error = error.__cause__ or error.__context__
    return None
