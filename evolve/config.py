"""Experiment configuration: TOML files read into typed, validated pydantic models.

``evolve/experiments/*.toml`` hold the defaults of each built-in experiment (SPEC §2-§6,
"(ours)" where the paper is silent); a task's ``defaults`` file is the base its configs
override. A user file names its task in ``[experiment] kind`` (a registered task, e.g.
``tmaze``, ``eight-goal``, or a ``package.module:Name`` reference) and overrides any subset of
that task's defaults. The ``[fitness]`` table is the task's own model. Unknown sections or
keys, wrong types and out-of-range values are refused with one line naming the key, the value
and what is allowed (:class:`ConfigError`); the allowed names of mazes, drives, IR tables,
architectures and tasks come from their registries.
"""
from __future__ import annotations

import copy
import tomllib
from typing import Annotated
from pathlib import Path
import tomli_w
from pydantic import SerializeAsAny, ValidationError, field_validator, model_validator

from khepera_mj import robot
from khepera_mj.controller import ARCHITECTURES, Architecture
from khepera_mj.files import atomic_write_text
from khepera_mj.genome import GenomeLayout
from khepera_mj.maze import MAZES, MazeError, MazeParams, build_layout, maze_from_dict
from khepera_mj.registry import RegistryError
from khepera_mj.sensors import RESPONSE_TABLES, IRModel
from khepera_mj.sim import SimConfig
from evolve.schema import Field, FitnessSection, Section
from evolve.tasks import TASKS

EXPERIMENTS_DIR = Path(__file__).resolve().parent / "experiments"
NAMED = tuple(sorted(p.stem for p in EXPERIMENTS_DIR.glob("*.toml")))


class ConfigError(ValueError):
    """An invalid configuration; the message is one line naming the key."""


def _registered(registry, value: str) -> str:
    try:
        registry.get(value)
    except RegistryError:
        raise ValueError(registry.choices()) from None
    return value


class ExperimentSection(Section):
    kind: str = Field(description="a task: " + "one of the registered tasks")
    name: str = Field(default="", description="a name for the runs")

    @field_validator("kind")
    @classmethod
    def _kind(cls, v):
        return _registered(TASKS, v)


class MazeSection(Section):
    """A named maze, its parameters, or a named maze with some changed."""

    name: str | None = Field(default=None, description="a maze")
    depth: int | None = Field(default=None, ge=1, le=8, description="an integer in [1, 8]")
    lengths: list[float] | None = Field(default=None, min_length=2,
                                        description="corridor lengths in m, depth + 1 of them")
    scale: float | None = Field(default=None, gt=0, le=10, description="a number in (0, 10]")
    width: float | None = Field(default=None, ge=0.08, le=1.0,
                                description="a width in m in [0.08, 1]")

    @field_validator("name")
    @classmethod
    def _name(cls, v):
        return v if v is None else _registered(MAZES, v)

    def params(self) -> MazeParams:
        return maze_from_dict(self.model_dump(exclude_none=True))


class SimSection(Section):
    drive: str = Field(default="planar", description=f"one of {', '.join(robot.DRIVES)}")
    control_dt: float = Field(default=0.032, ge=0.001, le=1.0, description="seconds in [0.001, 1]")
    timestep: float | None = Field(default=None, ge=0.0005, le=0.1,
                                   description="seconds in [0.0005, 0.1]")
    motor_noise: bool = Field(default=True, description="true or false")
    motor_noise_prob: float = Field(default=0.2, ge=0, le=1, description="a probability in [0, 1]")
    sensor_noise: bool = Field(default=True, description="true or false")
    ir_table: str = Field(default="webots", description=f"one of {', '.join(RESPONSE_TABLES)}")
    ir_noise: float = Field(default=0.05, ge=0, le=0.99, description="a fraction in [0, 0.99]")
    stop_on_collision: bool = Field(default=False, description="true or false")
    stop_on_goal: bool = Field(default=False, description="true or false")

    @field_validator("drive")
    @classmethod
    def _drive(cls, v):
        if v not in robot.DRIVES:
            raise ValueError(f"one of {', '.join(robot.DRIVES)}")
        return v

    @field_validator("ir_table")
    @classmethod
    def _table(cls, v):
        if v not in RESPONSE_TABLES:
            raise ValueError(f"one of {', '.join(RESPONSE_TABLES)}")
        return v

    def sim_config(self) -> SimConfig:
        return SimConfig(control_dt=self.control_dt, timestep=self.timestep,
                         motor_noise=self.motor_noise, motor_noise_prob=self.motor_noise_prob,
                         ir=IRModel(self.ir_table, self.ir_noise), sensor_noise=self.sensor_noise,
                         stop_on_collision=self.stop_on_collision, stop_on_goal=self.stop_on_goal)


_GROUPS = ('a list of [name, size in [0, 64], level] groups after the preset\'s, e.g. '
           '[["relay", 2, "relay"]]')


class NetworkSection(Section):
    """A registered architecture preset built from group sizes; ``inputs`` (levels that get the
    IR inputs) and ``connections`` ([target, source] level pairs) replace the preset's, and
    ``add_groups`` appends groups, in new levels or the preset's last."""

    connectivity: str = Field(default="hierarchical", description="an architecture")
    n_lower_hidden: int = Field(default=4, ge=0, le=64, description="an integer in [0, 64]")
    n_control: int = Field(default=2, ge=1, le=16, description="an integer in [1, 16]")
    n_task: int = Field(default=2, ge=0, le=16, description="an integer in [0, 16]")
    n_higher_hidden: int = Field(default=2, ge=0, le=64, description="an integer in [0, 64]")
    v_max: int = Field(default=10, ge=1, le=127, description="Khepera units in [1, 127]")
    inputs: list[str] | None = Field(default=None, description="a list of level names")
    connections: list[list[str]] | None = Field(
        default=None, description="a list of [target level, source level] pairs")
    groups: dict[str, Annotated[int, Field(ge=0, le=64)]] = Field(
        default={}, description="sizes of a preset's further groups, e.g. {top = 2}")
    add_groups: list[list[str | int]] = Field(
        default=[], description=_GROUPS)

    @field_validator("connectivity")
    @classmethod
    def _connectivity(cls, v):
        return _registered(ARCHITECTURES, v)

    @field_validator("add_groups")
    @classmethod
    def _add_groups(cls, v):
        for g in v:
            if not (len(g) == 3 and isinstance(g[0], str) and isinstance(g[2], str)
                    and isinstance(g[1], int) and 0 <= g[1] <= 64):
                raise ValueError(_GROUPS)
        return v

    def architecture(self) -> Architecture:
        return Architecture.from_preset(
            self.connectivity, n_lower_hidden=self.n_lower_hidden, n_control=self.n_control,
            n_task=self.n_task, n_higher_hidden=self.n_higher_hidden, v_max=float(self.v_max),
            inputs=self.inputs, connections=self.connections, add_groups=self.add_groups,
            **{f"n_{name}": size for name, size in self.groups.items()})


_PAIR = "[lo, hi] with lo < hi"


class GenomeSection(Section):
    bits_per_param: int = Field(default=8, ge=1, le=16, description="an integer in [1, 16]")
    weight: list[float] = Field(default=[-5.0, 5.0], min_length=2, max_length=2, description=_PAIR)
    bias: list[float] = Field(default=[-5.0, 5.0], min_length=2, max_length=2, description=_PAIR)
    tau: list[float] = Field(default=[1.0, 100.0], min_length=2, max_length=2,
                             description="[lo, hi] with 1 <= lo < hi")
    gamma_task0: list[float] = Field(default=[-10.0, 10.0], min_length=2, max_length=2,
                                     description=_PAIR)
    block_ranges: dict[str, Annotated[list[float], Field(min_length=2, max_length=2)]] = Field(
        default={}, description="[lo, hi] ranges of single genome blocks by name, in place of "
                                "their kind's, e.g. {tau_relay = [30.0, 100.0]}")
    freeze: list[str] = Field(default=[], description="genome block names copied from --lower")
    seed: list[str] = Field(default=[], description="genome block names the initial population "
                                                    "takes from --lower (then evolved)")

    @field_validator("weight", "bias", "gamma_task0", "tau")
    @classmethod
    def _pair(cls, v, info):
        if not v[0] < v[1] or (info.field_name == "tau" and v[0] < 1):
            raise ValueError("[lo, hi] with 1 <= lo < hi" if info.field_name == "tau" else _PAIR)
        return v

    def ranges(self) -> dict[str, tuple]:
        blocks = {name: (*r, "log") if name.startswith("tau_") else tuple(r)
                  for name, r in self.block_ranges.items()}
        return {"weight": tuple(self.weight), "bias": tuple(self.bias),
                "tau": (*self.tau, "log"), "gamma_task0": tuple(self.gamma_task0), **blocks}


class GASection(Section):
    population: int = Field(default=80, ge=2, le=100000, description="an integer >= 2")
    parents: int | None = Field(default=None, ge=1, le=100000,
                                description="an integer >= 1 and <= population "
                                            "(default: population / 4, the paper's 20 of 80)")
    mutation_rate: float = Field(default=0.02, ge=0, le=1,
                                 description="a per-bit probability in [0, 1]")
    generations: int = Field(default=200, ge=1, le=1000000, description="an integer >= 1")
    seed: int = Field(default=0, ge=0, le=2**63 - 1, description="an integer >= 0")


class EvalSection(Section):
    batch_size: int = Field(default=240, ge=1, le=100000,
                            description="robots per simulator batch, >= 1")


class PostEvalSection(Section):
    trials: int = Field(default=10, ge=1, le=100000, description="trials per epoch, >= 1")
    stable_fraction: float = Field(default=0.7, ge=0, le=1, description="a fraction in [0, 1]")


class EpisodesSection(Section):
    every: int = Field(default=0, ge=0,
                       description="generations between logged episodes (0: final only)")


class Config(Section):
    """A whole experiment: what ``config.toml`` in a run folder holds."""

    experiment: ExperimentSection
    maze: MazeSection
    sim: SimSection = SimSection()
    network: NetworkSection = NetworkSection()
    genome: GenomeSection = GenomeSection()
    ga: GASection = GASection()
    fitness: SerializeAsAny[FitnessSection]
    eval: EvalSection = EvalSection()
    post_eval: PostEvalSection = PostEvalSection()
    episodes: EpisodesSection = EpisodesSection()

    @model_validator(mode="after")
    def _consistent(self):
        ga = self.ga
        if ga.parents is not None and ga.parents > ga.population:
            raise ValueError(f"ga.parents = {ga.parents} exceeds ga.population = "
                             f"{ga.population}; expected parents <= population")
        return self

    @property
    def parents(self) -> int:
        """Parents per generation: ``ga.parents``, else a quarter of the population."""
        return self.ga.parents if self.ga.parents is not None else max(1, self.ga.population // 4)

    @property
    def task_class(self):
        return TASKS.get(self.experiment.kind)

    def to_dict(self) -> dict:
        d = self.model_dump(exclude_none=True)
        d["ga"]["parents"] = self.parents
        return d

    def replace(self, **changes: dict) -> "Config":
        """A copy with some keys changed: ``cfg.replace(ga={"seed": 3})``, validated."""
        d = self.to_dict()
        for section, table in changes.items():
            d.setdefault(section, {}).update(table)
        return validate(d, "config")


def _first_error(e: ValidationError, model, where: str) -> ConfigError:
    err = e.errors()[0]
    loc = [str(p) for p in err["loc"]]
    kind = err["type"]
    if kind == "extra_forbidden":
        if len(loc) == 1:
            return ConfigError(f"{where}: unknown section [{loc[0]}]; allowed: "
                               f"{', '.join(model.model_fields)}")
        section = getattr(model, "model_fields", {}).get(loc[0])
        allowed = ", ".join(section.annotation.model_fields) if section is not None and \
            hasattr(section.annotation, "model_fields") else ""
        return ConfigError(f"{where}: unknown key {'.'.join(loc)}; allowed in [{loc[0]}]: "
                           f"{allowed}")
    if kind == "missing":
        if loc == ["experiment", "kind"]:
            return ConfigError(f"{where}: missing experiment.kind; expected {TASKS.choices()}")
        return ConfigError(f"{where}: missing key {'.'.join(loc)}")
    if not loc:  # a check across keys
        return ConfigError(f"{where}: {err['msg'].removeprefix('Value error, ')}")
    expected = err["msg"].removeprefix("Value error, ") if kind == "value_error" else None
    if expected is None:
        field = model
        for part in loc:
            info = getattr(field, "model_fields", {}).get(part)
            if info is None:
                break
            expected, field = info.description, info.annotation
        expected = expected or err["msg"]
    key = ".".join(p for p in loc if not p.isdigit())
    value = err.get("input")
    return ConfigError(f"{where}: {key} = {value!r} is invalid; expected {expected}")


def validate(data: dict, where: str) -> Config:
    """A config from plain TOML data (every section present or defaulted)."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: not a table of sections")
    data = copy.deepcopy(data)
    experiment = data.get("experiment")
    if not isinstance(experiment, dict) or "kind" not in experiment:
        raise ConfigError(f"{where}: missing experiment.kind; expected {TASKS.choices()}")
    try:
        task = TASKS.get(experiment["kind"]) if isinstance(experiment["kind"], str) else None
    except RegistryError:
        task = None
    if task is None:
        raise ConfigError(f"{where}: experiment.kind = {experiment['kind']!r} is invalid; "
                          f"expected {TASKS.choices()}")
    fitness = data.get("fitness", {})
    if not isinstance(fitness, dict):
        raise ConfigError(f"{where}: [fitness] must be a table of keys")
    try:
        data["fitness"] = task.Settings.model_validate(fitness)
    except ValidationError as e:
        raise _first_error(_relocate(e, "fitness"), Config, where) from None
    try:
        cfg = Config.model_validate(data)
    except ValidationError as e:
        raise _first_error(e, Config, where) from None
    try:  # the maze's geometry too (overlapping corridors...): refused before anything is written
        maze = build_layout(cfg.maze.params())
    except MazeError as e:
        raise ConfigError(f"{where}: [maze] {e}") from None
    try:
        arch = cfg.network.architecture()
    except ValidationError as e:
        raise _first_error(e, Config, where) from None
    except ValueError as e:
        raise ConfigError(f"{where}: {e}") from None
    try:
        task.check(cfg)
    except ValueError as e:
        raise ConfigError(f"{where}: {e}") from None
    try:  # and the genome (a range for a block the network lacks...)
        GenomeLayout(arch, task(cfg, maze).parameter_sets(),
                     bits_per_param=cfg.genome.bits_per_param, ranges=cfg.genome.ranges())
    except ValueError as e:
        raise ConfigError(f"{where}: genome: {e}") from None
    return cfg


def _relocate(e: ValidationError, section: str):
    """A fitness model's errors as if they were the config's, under ``section``."""
    class Wrapped:
        def errors(self):
            errs = e.errors()
            for err in errs:
                err["loc"] = (section, *err["loc"])
            return errs
    return Wrapped()


def _read(path: Path) -> dict:
    try:
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file; give {', '.join(NAMED)} or a TOML file")
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a folder; give {', '.join(NAMED)} or a TOML file")
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"{path}: cannot read as UTF-8 text ({type(e).__name__})")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML ({e})")
    if not data:
        raise ConfigError(f"{path}: empty config; it needs at least [experiment] kind")
    return data


def _merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for section, table in over.items():
        if isinstance(table, dict) and isinstance(out.get(section), dict):
            out[section].update(table)
        else:
            out[section] = table
    return out


def load_config(name_or_path: str | Path) -> Config:
    """A named experiment (``tmaze``, ``eight-goal``, ``smoke``) or a TOML file over its
    task's defaults, validated."""
    if str(name_or_path) in NAMED:
        path = EXPERIMENTS_DIR / f"{name_or_path}.toml"
        return validate(_read(path), str(path))
    path = Path(name_or_path)
    user = _read(path)
    experiment = user.get("experiment")
    if not isinstance(experiment, dict) or "kind" not in experiment:
        raise ConfigError(f"{path}: missing experiment.kind; expected {TASKS.choices()}")
    try:
        task = TASKS.get(experiment["kind"])
    except RegistryError:
        raise ConfigError(f"{path}: experiment.kind = {experiment['kind']!r} is invalid; "
                          f"expected {TASKS.choices()}") from None
    base = _read(Path(task.defaults)) if getattr(task, "defaults", None) else {}
    for section, table in user.items():  # refuse unknown sections before merging
        if section not in Config.model_fields:
            raise ConfigError(f"{path}: unknown section [{section}]; allowed: "
                              f"{', '.join(Config.model_fields)}")
        if not isinstance(table, dict):
            raise ConfigError(f"{path}: [{section}] must be a table of keys")
    user_ga = user.get("ga", {})
    if "population" in user_ga and "parents" not in user_ga:  # as --population does
        base.get("ga", {}).pop("parents", None)
    cfg = _merge(base, user)
    cfg.setdefault("experiment", {})
    if "name" not in user["experiment"]:
        cfg["experiment"]["name"] = path.stem
    return validate(cfg, str(path))


def loads_config(text: str, where: str) -> Config:
    """A resolved config written by :func:`save_config`."""
    try:
        return validate(tomllib.loads(text), where)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{where}: not valid TOML ({e})")


def dumps_config(cfg: Config) -> str:
    return tomli_w.dumps(cfg.to_dict())


def save_config(cfg: Config, path: str | Path) -> None:
    atomic_write_text(path, dumps_config(cfg))

