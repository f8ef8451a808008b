"""Experiment files: a base scenario, the keys to vary and how, and the plan of runs.

A run's values depend only on the experiment's seed and the run's place, so a plan is the same
whatever executes it, and an interrupted experiment resumes without drawing anything twice.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from postcrash.errors import InputError
from postcrash.scenario import Scenario, apply_sets, read_toml, validate

Value = float | int | str | bool


class Distribution(BaseModel):
    """How one key of ``[vary]`` varies: exactly one of uniform, normal, choice, grid."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True)

    uniform: list[float] | None = Field(
        None, description='`[a, b]`: drawn uniformly between a and b.')
    normal: list[float] | None = Field(
        None, description='`[mean, std]`: drawn from a normal distribution.')
    clip: list[float] | None = Field(
        None, description='`[lo, hi]`: with `normal`, the draw clipped to this range.')
    choice: list[Value] | None = Field(
        None, description='A list of values, one drawn at random for each run.')
    grid: list[Value] | None = Field(
        None, description=(
            'A list of values, each a grid point (grids combine as a cartesian product).'))

    @model_validator(mode="after")
    def _one_kind(self) -> Distribution:
        kinds = [k for k in ("uniform", "normal", "choice", "grid") if getattr(self, k) is not None]
        if len(kinds) != 1:
            raise ValueError("exactly one of uniform, normal, choice, grid")
        if self.clip is not None and self.normal is None:
            raise ValueError("clip goes with normal only")
        if self.uniform is not None:
            _pair(self.uniform, "uniform = [a, b]")
            if self.uniform[0] > self.uniform[1]:
                raise ValueError(f"uniform = {self.uniform}: expected a <= b")
        if self.normal is not None:
            _pair(self.normal, "normal = [mean, std]")
            if self.normal[1] < 0:
                raise ValueError(f"normal = {self.normal}: expected std >= 0")
        if self.clip is not None:
            _pair(self.clip, "clip = [lo, hi]")
            if self.clip[0] > self.clip[1]:
                raise ValueError(f"clip = {self.clip}: expected lo <= hi")
        for kind in ("choice", "grid"):
            values = getattr(self, kind)
            if values is not None and not values:
                raise ValueError(f"{kind} = []: expected at least one value")
        return self

    def draw(self, rng: np.random.Generator) -> Value:
        if self.uniform is not None:
            return float(rng.uniform(*self.uniform))
        if self.normal is not None:
            value = float(rng.normal(*self.normal))
            return float(np.clip(value, *self.clip)) if self.clip is not None else value
        return self.choice[int(rng.integers(len(self.choice)))]

    def representatives(self) -> list[Value]:
        """Values every run of this distribution may take, to check the key upfront."""
        if self.uniform is not None:
            return [0.5 * (self.uniform[0] + self.uniform[1])]
        if self.normal is not None:
            mean = self.normal[0]
            return [float(np.clip(mean, *self.clip)) if self.clip is not None else mean]
        return list(self.choice if self.choice is not None else self.grid)


def _pair(values: list[float], form: str) -> None:
    if len(values) != 2:
        raise ValueError(f"{values}: expected {form}")


class ExperimentFile(BaseModel):
    """An experiment file (``postcrash batch``): a base scenario and the keys to vary."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True)

    base: str = Field(
        description='The base scenario file, relative to the experiment file or absolute.')
    runs: int = Field(
        ge=1, description='[runs] Samples at each grid point (one point when nothing is a grid).')
    seed: int = Field(
        ge=0, description=(
            "[-] The experiment's seed: a run's values depend only on it and the run's place."))
    vary: dict[str, Distribution] = Field(
        {}, description=(
            'Scenario keys (`"collision.vy0"`) and how each varies: a distribution table.'))
    chunk_size: int = Field(
        default=250, ge=1, description='[runs] Model backend: runs a kernel call.')
    keep_runs: bool = Field(
        False, description="Host backends: keep each run's folder under `DIR/runs/`.")
    oracle: Literal["failed", "all", "none"] = Field(
        "none", description=(
            "The optimal-control oracle (DESIGN §3.11, model backend) for the runs that did "
            "not recover (`failed`), for `all`, or for `none`: its columns beside theirs."))


@dataclass(frozen=True)
class Run:
    index: int
    run_id: str
    point: dict[str, Value]  # the grid keys' values; the others are drawn by Experiment.values
    sample: int = 0  # the run's number within its grid point


@dataclass
class Experiment:
    path: Path
    spec: ExperimentFile
    base_path: Path
    base_data: dict
    base: Scenario

    @property
    def keys(self) -> list[str]:
        return list(self.spec.vary)

    def plan(self) -> list[Run]:
        """Grid points in the cartesian product of the grids (file order), ``runs`` samples at
        each."""
        vary = self.spec.vary
        grid_keys = [k for k, d in vary.items() if d.grid is not None]
        points = itertools.product(*(vary[k].grid for k in grid_keys))
        runs = []
        for p, point in enumerate(points):
            fixed = dict(zip(grid_keys, point, strict=True))
            for sample in range(self.spec.runs):
                index = p * self.spec.runs + sample
                runs.append(Run(index, f"{self.spec.seed}-{index:06d}", fixed, sample))
        return runs

    def values(self, run: Run) -> dict[str, Value]:
        """The run's value of every varied key: its grid point, and draws from a generator
        seeded by (seed, sample) alone, in the file's order. Every grid point draws the same
        samples (common random numbers): grid points are compared on the same impacts."""
        rng = np.random.default_rng([self.spec.seed, run.sample])
        return {key: run.point[key] if key in run.point else dist.draw(rng)
                for key, dist in self.spec.vary.items()}

    def key_types(self) -> dict[str, type]:
        """The Python type of each varied key's column."""
        types: dict[str, type] = {}
        for key, dist in self.spec.vary.items():
            values = dist.choice if dist.choice is not None else dist.grid
            kinds = {float} if values is None else {type(v) for v in values}
            types[key] = (str if str in kinds else bool if kinds == {bool} else
                          float if float in kinds else int)
        return types

    def item(self, run: Run) -> tuple[int, str, dict, dict[str, Value]]:
        """What a worker needs for a run: (index, run id, scenario data, varied values)."""
        values = self.values(run)
        return run.index, run.run_id, self.scenario_data(values), values

    def scenario_data(self, values: dict[str, Value]) -> dict:
        """The base scenario's data with the values set (each varied key was checked against
        the base when the experiment was loaded)."""
        # Deep: a varied key in a sub-section (collision.striker.speed) must not reach the
        # other runs' data through a shared table.
        data = copy.deepcopy(self.base_data)
        for key, value in values.items():
            *sections, name = key.split(".")
            table = data
            for section in sections:
                table = table.setdefault(section, {})
            table[name] = value
        return data

    def fingerprint(self) -> str:
        """What a resumed experiment must match: the experiment and its base scenario."""
        text = self.path.read_bytes() + b"\0" + self.base_path.read_bytes()
        return hashlib.sha256(text).hexdigest()


def load_experiment(path: str | Path) -> Experiment:
    """Read and check an experiment file: its keys, its base scenario and each varied key
    against the base.

    Args:
        path: The experiment file (TOML).

    Returns:
        The experiment, whose ``plan()`` lists every run.

    Raises:
        postcrash.errors.InputError: Naming the file, the key and what was expected.
    """
    path = Path(path)
    data = read_toml(path)
    try:
        spec = ExperimentFile.model_validate(data)
    except ValidationError as e:
        err = e.errors()[0]
        key = ".".join(str(p) for p in err["loc"])
        raise InputError(f"{path}: {key}: {err['msg'].removeprefix('Value error, ')}") from None
    base_path = Path(spec.base) if Path(spec.base).is_absolute() else path.parent / spec.base
    if not base_path.is_file():
        raise InputError(f"{path}: base = {spec.base!r}: expected an existing scenario file "
                         f"(looked for {base_path.resolve()})")
    base_data = read_toml(base_path)
    base_data.setdefault("name", base_path.stem)
    base = validate(copy.deepcopy(base_data), str(base_path), base=base_path.parent)
    for key, dist in spec.vary.items():
        for value in dist.representatives():
            data = copy.deepcopy(base_data)
            try:
                apply_sets(data, [f"{key}={json.dumps(value)}"], str(path))
                validate(data, str(base_path), base=base_path.parent)
            except InputError as e:
                raise InputError(f"{path}: vary.{key} = {value!r}: the base scenario does not "
                                 f"take it: {e}") from None
    return Experiment(path, spec, base_path, base_data, base)
