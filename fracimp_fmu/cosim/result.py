"""Recorded co-simulation results: per instance at its own rate, combined on a grid, CSV and plots.

Arrays are numpy structured arrays with a ``time`` field, like ``fmpy.simulate_fmu`` returns, so
``fmpy.util.plot_result`` works on them.
"""

import numpy as np

__all__ = ["Result"]


class Result:
    """Recorded variables.

    Attributes
    ----------
    instances : dict
        ``{instance: structured array}`` with ``time`` and the instance's recorded variables, one row at
        the start time and one after each of the instance's steps.
    timing : dict
        Wall times of the run: ``setup_s`` (validation, loading, initialisation), ``stepping_s``.
    """

    def __init__(self, instances, timing=None):
        self.instances = instances
        self.timing = timing or {}

    def __getitem__(self, name):
        """``result['plant.x']`` -> ``(time, values)`` at the instance's own rate."""
        inst, _, var = name.partition(".")
        rec = self.instances[inst]
        return rec["time"], rec[var]

    @property
    def names(self):
        return [f"{i}.{v}" for i, rec in self.instances.items() for v in rec.dtype.names[1:]]

    def combined(self, grid=None):
        """All recorded variables on one time grid (zero-order hold of each instance's samples).

        ``grid`` defaults to the time rows of the instance with the most rows. Field names are
        ``instance.variable``.
        """
        if grid is None:
            grid = max((rec["time"] for rec in self.instances.values()), key=len)
        grid = np.asarray(grid, dtype=float)
        out = np.zeros(grid.size, dtype=[("time", float)] + [(n, float) for n in self.names])
        out["time"] = grid
        for inst, rec in self.instances.items():
            # Tolerance: grid times and record times come from the same integer clock but may be
            # formed differently; a sample belongs to the grid point it lies on.
            span = max(1.0, float(np.max(np.abs(rec["time"]))))
            idx = np.searchsorted(rec["time"], grid + 1e-12 * span, side="right") - 1
            idx = np.clip(idx, 0, rec.size - 1)
            for var in rec.dtype.names[1:]:
                out[f"{inst}.{var}"] = rec[var][idx]
        return out

    def to_csv(self, path, grid=None):
        """Write :meth:`combined` as CSV with a header ``time,instance.variable,...``."""
        data = self.combined(grid)
        columns = np.column_stack([data[n] for n in data.dtype.names])
        np.savetxt(path, columns, delimiter=",", header=",".join(data.dtype.names), comments="", fmt="%.17g")

    def plot(self, path, names=None, title=None):
        """Plot recorded variables (one panel each) into a PNG."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        names = names or self.names
        fig, axes = plt.subplots(len(names), 1, sharex=True, figsize=(8, 1.8 * len(names) + 0.8),
                                 squeeze=False)
        for ax, name in zip(axes[:, 0], names):
            t, y = self[name]
            ax.step(t, y, where="post", lw=1)
            ax.set_ylabel(name, rotation=0, ha="right", va="center")
            ax.grid(alpha=0.3)
        axes[-1, 0].set_xlabel("time [s]")
        if title:
            fig.suptitle(title)
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
