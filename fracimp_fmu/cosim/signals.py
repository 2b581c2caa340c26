"""Input signals for unconnected FMU inputs: constant, step, ramp, sine, chirp, multisine, CSV tables.

A signal is plain data (so a system file can hold it) evaluated vectorised at an array of times [s].
"""

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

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


@dataclass
class Signal:
    """A signal of ``kind`` with parameters ``args`` (see :data:`KINDS`).

    Examples
    --------
    >>> Signal("sine", {"amplitude": 2.0, "frequency": 5.0}).evaluate([0.05])
    array([2.4492936e-16])
    """

    kind: str
    args: dict = field(default_factory=dict)
    base_dir: Path = field(default=Path("."), repr=False, compare=False)

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"signal kind {self.kind!r} is unknown; choose one of {sorted(KINDS)}")
        allowed = KINDS[self.kind]
        unknown = set(self.args) - set(allowed)
        if unknown:
            raise ValueError(f"{self.kind} signal: unknown key(s) {sorted(unknown)}; allowed {sorted(allowed)}")
        missing = [k for k, v in allowed.items() if v is None and k not in self.args]
        if missing:
            raise ValueError(f"{self.kind} signal: missing key(s) {missing}")
        self.params = {**allowed, **self.args}
        if self.kind == "table":
            self._table = _read_table(Path(self.base_dir, self.params["file"]), self.params["column"])
            if self.params["interpolation"] not in ("linear", "hold"):
                raise ValueError("table signal: interpolation must be 'linear' or 'hold'")
        elif self.kind == "multisine":
            f, ph = (np.asarray(self.params[k], dtype=float) for k in ("frequencies", "phases"))
            if f.ndim != 1 or f.shape != ph.shape or f.size == 0 or not np.all(np.isfinite(f) & np.isfinite(ph)):
                raise ValueError("multisine signal: frequencies and phases must be equally long lists of numbers")
        else:
            for k, v in self.params.items():
                if not np.isfinite(float(v)) and k != "stop_time":
                    raise ValueError(f"{self.kind} signal: {k} = {v!r} must be finite")
        if self.kind == "chirp" and not float(self.params["duration"]) > 0:
            raise ValueError(f"chirp signal: duration = {self.params['duration']!r} must be > 0 s")

    @classmethod
    def from_value(cls, value, base_dir=Path(".")):
        """A number is a constant; a table ``{kind = ..., ...}`` is a signal of that kind."""
        if isinstance(value, (int, float)):
            return cls("constant", {"value": float(value)})
        if isinstance(value, dict) and "kind" in value:
            args = {k: v for k, v in value.items() if k != "kind"}
            return cls(value["kind"], args, base_dir)
        raise ValueError(f"input signal {value!r} must be a number or a table with a 'kind' key")

    def to_value(self):
        """Inverse of :meth:`from_value` (for writing a system file)."""
        if self.kind == "constant":
            return self.params["value"]
        return {"kind": self.kind, **self.args}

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


def _read_table(path, column):
    """Read ``time`` and ``column`` from a CSV file with a header row."""
    if not path.is_file():
        raise ValueError(f"table signal: file {str(path)!r} does not exist")
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header = [h.strip() for h in rows[0]]
    if "time" not in header or column not in header:
        raise ValueError(f"table signal: {str(path)!r} needs columns 'time' and {column!r}; it has {header}")
    data = np.array([[float(r[header.index("time")]), float(r[header.index(column)])] for r in rows[1:] if r])
    if data.size == 0 or np.any(np.diff(data[:, 0]) < 0):
        raise ValueError(f"table signal: {str(path)!r} must have rows with non-decreasing time")
    return data[:, 0], data[:, 1]
