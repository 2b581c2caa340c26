"""Input signals for unconnected FMU inputs: constant, step, ramp, sine, chirp, multisine, CSV tables.

A signal is plain data (so a system file can hold it) evaluated vectorised at an array of times [s].
"""

import csv
import difflib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import schema
from .schema import SchemaError

__all__ = ["Signal", "KINDS"]

# Allowed keys per kind, with defaults (None = required).
KINDS = {
    "constant": {"value": None},
    "step": {"before": 0.0, "after": 1.0, "time": 0.0},
    "ramp": {"start_time": 0.0, "slope": 1.0, "offset": 0.0, "stop_time": np.inf},
    "sine": {"amplitude": 1.0, "frequency": None, "phase": 0.0, "offset": 0.0, "start_time": 0.0},
    "chirp": {"amplitude": 1.0, "f0": None, "f1": None, "duration": None, "offset": 0.0, "start_time": 0.0},
    "multisine": {"amplitude": 1.0, "frequencies": None, "phases": None, "offset": 0.0},
    "table": {"file": None, "column": None, "interpolation": "linear"},
}


# Keys that are not numbers (every other key is a finite number; a ramp's stop_time may be inf).
TEXT_KEYS = {"file", "column", "interpolation"}
LIST_KEYS = {"frequencies", "phases"}


@dataclass
class Signal:
    """A signal of ``kind`` with parameters ``args`` (see :data:`KINDS`).

    ``where`` names the signal in error messages (a system file gives ``inputs.'plant.F_h'``).

    Examples
    --------
    >>> Signal("sine", {"amplitude": 2.0, "frequency": 5.0}).evaluate([0.05])
    array([2.4492936e-16])
    """

    kind: str
    args: dict = field(default_factory=dict)
    base_dir: Path = field(default=Path("."), repr=False, compare=False)
    where: str = field(default="signal", repr=False, compare=False)

    def __post_init__(self):
        where = self.where
        if self.kind not in KINDS:
            close = difflib.get_close_matches(str(self.kind), list(KINDS), n=1)
            hint = f"did you mean {close[0]!r}?" if close else f"choose one of {', '.join(KINDS)}"
            raise SchemaError(f"{where}.kind = {self.kind!r}: unknown signal kind; {hint}")
        allowed = KINDS[self.kind]
        schema.table(self.args, where)
        schema.check_keys(self.args, list(allowed), where)
        missing = [k for k, v in allowed.items() if v is None and k not in self.args]
        if missing:
            raise SchemaError(f"{where}: a {self.kind} signal needs {', '.join(map(repr, missing))}")
        self.params = {**allowed, **self.args}
        for k, v in self.args.items():
            at = f"{where}.{k}"
            if k in TEXT_KEYS:
                schema.text(v, at, ("linear", "hold") if k == "interpolation" else None)
            elif k in LIST_KEYS:
                if (not isinstance(v, list) or not v
                        or not all(schema.is_number(x) for x in v)):
                    raise SchemaError(f"{at} = {v!r}: must be a non-empty list of numbers")
                for j, x in enumerate(v):
                    schema.real(x, f"{at}[{j}]")
            elif not (self.kind == "ramp" and k == "stop_time" and v == np.inf):
                self.params[k] = schema.real(v, at)
        if self.kind == "table":
            self._table = _read_table(Path(self.base_dir, self.params["file"]), self.params["column"], where)
        elif self.kind == "multisine" and len(self.params["frequencies"]) != len(self.params["phases"]):
            raise SchemaError(f"{where}: frequencies and phases must be equally long")
        if self.kind == "chirp":
            schema.real(self.params["duration"], f"{where}.duration", lo=0.0, lo_open=True, unit="s")

    @classmethod
    def from_value(cls, value, base_dir=Path("."), where="signal"):
        """A number is a constant; a table ``{kind = ..., ...}`` is a signal of that kind."""
        if schema.is_number(value):
            return cls("constant", {"value": value}, where=where)
        if isinstance(value, dict) and "kind" in value:
            args = {k: v for k, v in value.items() if k != "kind"}
            return cls(value["kind"], args, base_dir, where)
        raise SchemaError(f"{where} = {value!r}: must be a number or a table with a 'kind' key")

    def to_value(self):
        """Inverse of :meth:`from_value` (for writing a system file)."""
        if self.kind == "constant":
            return self.params["value"]
        return {"kind": self.kind, **self.args}

    @property
    def rows(self):
        """``(times, values)``: the rows of a table signal, as read from its file (arrays)."""
        if self.kind != "table":
            raise AttributeError(f"a {self.kind} signal has no rows; only a table signal has")
        return self._table

    def evaluate(self, t):
        """Signal values at times ``t`` [s] (array)."""
        t = np.asarray(t, dtype=float)
        p = self.params
        if self.kind == "constant":
            return np.full(t.shape, float(p["value"]))
        if self.kind == "step":
            return np.where(t >= p["time"], float(p["after"]), float(p["before"]))
        if self.kind == "ramp":
            tau = np.clip(t, p["start_time"], p["stop_time"]) - p["start_time"]
            return p["offset"] + p["slope"] * tau
        if self.kind == "sine":
            tau = t - p["start_time"]
            y = p["amplitude"] * np.sin(2 * np.pi * p["frequency"] * tau + p["phase"])
            return p["offset"] + np.where(tau >= 0, y, 0.0)
        if self.kind == "chirp":
            # Linear chirp from f0 to f1 over duration: phase = 2 pi (f0 tau + (f1 - f0) tau^2 / (2 D)).
            tau = np.clip(t - p["start_time"], 0.0, p["duration"])
            k = (p["f1"] - p["f0"]) / p["duration"]
            y = p["amplitude"] * np.sin(2 * np.pi * (p["f0"] * tau + 0.5 * k * tau**2))
            inside = (t >= p["start_time"]) & (t <= p["start_time"] + p["duration"])
            return p["offset"] + np.where(inside, y, 0.0)
        if self.kind == "multisine":
            # Sum of sines (identification input): amplitude each, at the given frequencies [Hz] and phases.
            f = np.asarray(p["frequencies"], dtype=float)
            ph = np.asarray(p["phases"], dtype=float)
            waves = np.sin(2 * np.pi * f * t[..., None] + ph)
            return p["offset"] + p["amplitude"] * waves.sum(axis=-1)
        times, values = self._table
        if p["interpolation"] == "hold":
            idx = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 1)
            return values[idx]
        return np.interp(t, times, values)


def _read_table(path, column, where):
    """Read ``time`` and ``column`` from a CSV file with a header row."""
    if not path.is_file():
        raise SchemaError(f"{where}.file = {str(path)!r}: no such file")
    try:
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise SchemaError(f"{where}.file = {str(path)!r}: cannot read it as CSV: {e}") from None
    header = [h.strip() for h in rows[0]] if rows else []
    if "time" not in header or column not in header:
        raise SchemaError(f"{where}.file = {str(path)!r}: needs columns 'time' and {column!r}; it has {header}")
    try:
        data = np.array([[float(r[header.index("time")]), float(r[header.index(column)])] for r in rows[1:] if r])
    except (ValueError, IndexError) as e:
        raise SchemaError(f"{where}.file = {str(path)!r}: a row is not numbers: {e}") from None
    if data.size == 0 or not np.all(np.isfinite(data)) or np.any(np.diff(data[:, 0]) < 0):
        raise SchemaError(f"{where}.file = {str(path)!r}: needs rows of finite numbers with non-decreasing time")
    return data[:, 0], data[:, 1]
