"""A co-simulation system: FMU instances, connections, input signals, parameters, what to record.

Defined in Python or in a TOML file (:func:`load_system`, :func:`save_system`). Paths in a file are
relative to the file. Variables are named ``instance.variable`` throughout.
"""

import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import tomli_w

from .signals import Signal

__all__ = ["Instance", "Connection", "System", "load_system", "save_system", "split_name", "system_from_dict",
           "system_to_dict"]

ALGORITHMS = ("jacobi", "gauss-seidel")


def split_name(name):
    """``'inst.var' -> ('inst', 'var')``; the variable part may itself contain dots."""
    inst, dot, var = str(name).partition(".")
    if not dot or not inst or not var:
        raise ValueError(f"{name!r} must be written 'instance.variable'")
    return inst, var


@dataclass
class Instance:
    """One FMU instance: its name, FMU file, communication step [s] and parameter overrides."""

    name: str
    fmu: Path
    step: float
    parameters: dict = field(default_factory=dict)

    def __post_init__(self):
        self.fmu = Path(self.fmu)
        if not self.name or "." in self.name:
            raise ValueError(f"instance name {self.name!r} must be non-empty and contain no '.'")
        if not (isinstance(self.step, (int, float)) and self.step > 0):
            raise ValueError(f"instance {self.name!r}: step = {self.step!r} must be a positive number of seconds")


@dataclass(frozen=True)
class Connection:
    """``source -> target``, each ``'instance.variable'``: an output feeding an input."""

    source: str
    target: str

    def __post_init__(self):
        split_name(self.source)
        split_name(self.target)

    def __str__(self):
        return f"{self.source} -> {self.target}"


@dataclass
class System:
    """A system of FMU instances.

    Parameters
    ----------
    instances : list of Instance
    connections : list of Connection
    inputs : dict
        ``'instance.variable' -> Signal`` for unconnected inputs.
    start_time, stop_time : float
        Experiment interval [s].
    record : list of str, optional
        Variables to record; default every output of every instance.
    algorithm : {'jacobi', 'gauss-seidel'}
        Transfer scheme (DESIGN.md §6). Gauss-Seidel steps due instances in ``order``.
    order : list of str, optional
        Instance order for Gauss-Seidel (default: as listed).
    resolution : float
        Base clock tick [s]; every step must be an integer number of ticks (default 1 ns, as libcosim).
    """

    instances: list = field(default_factory=list)
    connections: list = field(default_factory=list)
    inputs: dict = field(default_factory=dict)
    start_time: float = 0.0
    stop_time: float = 1.0
    record: list | None = None
    algorithm: str = "jacobi"
    order: list | None = None
    resolution: float = 1e-9

    def __post_init__(self):
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm = {self.algorithm!r} must be one of {ALGORITHMS}")
        if not (self.resolution > 0):
            raise ValueError(f"resolution = {self.resolution!r} must be > 0 s")
        if not self.stop_time > self.start_time:
            raise ValueError(f"stop_time = {self.stop_time!r} must be after start_time = {self.start_time!r}")
        names = [i.name for i in self.instances]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ValueError(f"instance name(s) {duplicates} are used more than once")

    def instance(self, name):
        for inst in self.instances:
            if inst.name == name:
                return inst
        raise KeyError(f"no instance named {name!r}; instances are {[i.name for i in self.instances]}")

    def add(self, name, fmu, step, **parameters):
        """Add an instance; returns ``self`` so calls chain."""
        self.instances.append(Instance(name, fmu, step, parameters))
        self.__post_init__()
        return self

    def connect(self, source, target):
        self.connections.append(Connection(source, target))
        return self

    def drive(self, target, signal):
        """Drive an unconnected input with a :class:`Signal` (or a number: a constant)."""
        split_name(target)
        self.inputs[target] = signal if isinstance(signal, Signal) else Signal.from_value(signal)
        return self


def load_system(path):
    """Read a :class:`System` from a TOML file (format: see ``orchestration/*.toml``)."""
    path = Path(path)
    with open(path, "rb") as f:
        doc = tomllib.load(f)
    return system_from_dict(doc, path.parent, source=path)


def save_system(system, path):
    """Write ``system`` as a TOML file that :func:`load_system` reads back."""
    path = Path(path)
    with open(path, "wb") as f:
        tomli_w.dump(system_to_dict(system, path.parent), f)


def system_from_dict(doc, base=".", source="system"):
    """A :class:`System` from the document a system file holds (a dict, as ``tomllib`` reads it).

    Relative FMU and table paths are relative to ``base``; ``source`` names the document in errors.
    """
    base = Path(base)
    unknown = set(doc) - {"experiment", "instances", "connections", "inputs", "record"}
    if unknown:
        raise ValueError(f"{source}: unknown section(s) {sorted(unknown)}")
    exp = doc.get("experiment", {})
    instances = []
    for name, spec in doc.get("instances", {}).items():
        missing = {"fmu", "step"} - set(spec)
        if missing:
            raise ValueError(f"{source}: instance {name!r} lacks {sorted(missing)}")
        fmu = Path(spec["fmu"])
        instances.append(Instance(name, fmu if fmu.is_absolute() else base / fmu, spec["step"],
                                  dict(spec.get("parameters", {}))))
    connections = [Connection(c["from"], c["to"]) for c in doc.get("connections", [])]
    inputs = {k: Signal.from_value(v, base) for k, v in doc.get("inputs", {}).items()}
    record = doc.get("record", {}).get("variables")
    return System(instances, connections, inputs, start_time=exp.get("start_time", 0.0),
                  stop_time=exp.get("stop_time", 1.0), record=record,
                  algorithm=exp.get("algorithm", "jacobi"), order=exp.get("order"),
                  resolution=exp.get("resolution", 1e-9))


def system_to_dict(system, base=None):
    """The document of a system file for ``system`` (inverse of :func:`system_from_dict`).

    FMU and table paths are written relative to ``base``, or absolute when ``base`` is ``None`` (a
    document that does not depend on the working directory, as a sweep sends to its workers).
    """
    def where(p):
        p = Path(p).resolve()
        return (p if base is None else Path(os.path.relpath(p, Path(base).resolve()))).as_posix()

    exp = {"start_time": system.start_time, "stop_time": system.stop_time,
           "algorithm": system.algorithm, "resolution": system.resolution}
    if system.order:
        exp["order"] = list(system.order)
    doc = {"experiment": exp, "instances": {}}
    for inst in system.instances:
        doc["instances"][inst.name] = {"fmu": where(inst.fmu), "step": inst.step,
                                       "parameters": dict(inst.parameters)}
    doc["connections"] = [{"from": c.source, "to": c.target} for c in system.connections]
    doc["inputs"] = {}
    for k, s in system.inputs.items():
        value = s.to_value()
        if s.kind == "table":
            value["file"] = where(Path(s.base_dir, s.params["file"]))
        doc["inputs"][k] = value
    if system.record is not None:
        doc["record"] = {"variables": list(system.record)}
    return doc
