"""The one recorder: what the subsystems (or the monolithic structure) declare, in one file.

Each participant declares a :class:`~railcosim.cosim.subsystem.Recording`; the recorder takes
their union in a :class:`~railcosim.io.results.ResultWriter`, in priority order: a coordinate
or variable declared twice is written once, from the first declaration (for X–X both sides hold
the contact; the upper's contact force is recorded).  A dimension used but not declared (e.g.
the coupling variables of a foreign subsystem) gets an index coordinate.  The recorder never
looks into a concrete subsystem: a remote side records exactly what a local one does.
"""
from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from ..cosim.subsystem import Recording
from ..io.results import ResultWriter


class Recorder:
    """Declares the union of ``recordings`` in ``writer``; writes rows and snapshots.

    ``dim_sizes`` gives the lengths of dimensions that no recording may declare (``dim -> n``);
    those left undeclared get an index coordinate.
    """

    def __init__(self, writer: ResultWriter, recordings: Iterable[Recording],
                 dim_sizes: dict[str, int] | None = None):
        self.w = writer
        coords, series, snaps = {}, {}, {}
        for rec in recordings:
            for c in rec.coordinates:
                if c.name in coords and not np.array_equal(coords[c.name].values, c.values):
                    raise ValueError(f"coordinate {c.name!r} declared twice with other values")
                coords.setdefault(c.name, c)
            for v in rec.series:
                series.setdefault(v.name, v)
            for v in rec.snapshots:
                snaps.setdefault(v.name, v)
        for c in sorted(coords.values(), key=lambda c: c.dim is not None):  # dimensions first
            writer.add_coordinate(c.name, c.values, c.units, c.long_name, c.dim)
        for d, n in (dim_sizes or {}).items():
            if d not in coords:
                writer.add_coordinate(d, np.arange(n), "1", f"{d} index")
        for v in series.values():
            writer.add_series(v.name, v.dims, v.units, v.long_name, v.dtype, **v.attrs)
        for v in snaps.values():
            writer.add_snapshot(v.name, v.dims, v.units, v.long_name, **v.attrs)
        self.series, self.snapshots = list(series), list(snaps)

    def rows(self, t: np.ndarray, values: dict) -> None:
        """Many time rows at once (arrays with a leading time axis); names not declared are
        ignored."""
        self.w.append_block(t, {k: values[k] for k in self.series if k in values})

    def snapshot(self, t: float, values: dict) -> None:
        self.w.write_snapshot(t, {k: values[k] for k in self.snapshots if k in values})
