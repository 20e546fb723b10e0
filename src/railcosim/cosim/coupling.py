"""The coupling variables of a master as one flat vector, and their prediction over a macro step.

:class:`Layout` flattens the named input arrays of every subsystem once: entry ``e`` is the
input ``name`` of subsystem ``dst``, equal to the output of the same name of subsystem ``src``
(exactly one other subsystem must output it).  Buffers of the layout's length (the values, the
values at the start of the macro step, the rates) are preallocated; a subsystem's inputs are
one slice of a buffer (:meth:`Layout.spans`, the form
:meth:`~railcosim.cosim.subsystem.Subsystem.set_inputs_flat` takes), or a dict of views
(``name -> array``, the form of :meth:`~railcosim.cosim.subsystem.Subsystem.set_inputs`).

:class:`Extrapolation` predicts the coupling values at ``t + H`` from the last ``order + 1``
exchanged values (Lagrange polynomial through them).  A subsystem receives
``u(t + s) = u(t) + s (u_p(t + H) - u(t)) / H`` — linear, what the contract carries: for order 1
the extrapolated line itself; for order 2 the chord of the extrapolated parabola, whose slope is
the parabola's at mid-step (exact at both ends of the step, ``b s (H - s)`` off inside it for a
parabola ``a + c s + b s^2``).

:func:`parabola` gives Gauss–Seidel's quadratic interpolation (``interpolation = 2``) of an
earlier subsystem's outputs over ``[t, t + H]``: through ``u(t - H')`` (the previous exchange),
``u(t)`` and the fresh ``u(t + H)``, passed as rates and second derivatives to subsystems whose
``input_order`` is 2.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from ..errors import CoSimulationDiverged, SubsystemDiverged
from .subsystem import spans


@dataclass(frozen=True)
class Entry:
    """Input ``name`` (length ``n``, at ``slice``) of subsystem ``dst``, output of ``src``."""

    dst: int
    src: int
    name: str
    slice: slice


class Layout:
    """Flat coupling vector of ``subsystems`` connected by name (see the module docstring)."""

    def __init__(self, subsystems):
        self.subs = subsystems
        entries, pos = [], 0
        for i, sub in enumerate(subsystems):
            for name, n in sub.inputs.items():
                src = [j for j, other in enumerate(subsystems) if j != i and name in other.outputs]
                if len(src) != 1:
                    what = "no output of" if not src else "an output of several of"
                    others = [o.name for j, o in enumerate(subsystems) if j != i]
                    raise ValueError(f"{sub.name}: input {name!r} is {what} {others}")
                entries.append(Entry(i, src[0], name, slice(pos, pos + n)))
                pos += n
        self.entries, self.size = entries, pos
        self.by_src = [[e for e in entries if e.src == j] for j in range(len(subsystems))]

    def buffer(self) -> np.ndarray:
        return np.zeros(self.size)

    def views(self, buf: np.ndarray) -> list[dict[str, np.ndarray]]:
        """Per subsystem, its inputs in ``buf`` as ``name -> view``."""
        out = [{} for _ in self.subs]
        for e in self.entries:
            out[e.dst][e.name] = buf[e.slice]
        return out

    def index(self, entries) -> np.ndarray:
        """Positions in the flat vector of ``entries``."""
        return np.concatenate([np.arange(e.slice.start, e.slice.stop) for e in entries]
                              ) if entries else np.zeros(0, int)

    def blocks(self, entries) -> list[slice]:
        """The ``entries`` as consecutive slices of the vector ``buf[index(entries)]``."""
        out, pos = [], 0
        for e in entries:
            n = e.slice.stop - e.slice.start
            out.append(slice(pos, pos + n))
            pos += n
        return out

    def targets(self, src: int, entries=None) -> "Targets":
        """Where :meth:`gather` writes the outputs of ``src`` (its ``entries``, default all)."""
        return Targets(src, self.by_src[src] if entries is None else entries, self.subs[src])

    def gather(self, buf: np.ndarray, targets: "Targets", t: float, config: str) -> None:
        """Write the outputs of subsystem ``targets.src`` into ``buf`` at ``targets``, all its
        outputs checked finite (else :class:`CoSimulationDiverged` naming one and ``t``)."""
        out = targets.read()
        if not _scatter(buf, targets.dst, out, targets.at):
            sub = self.subs[targets.src]
            k = next(k for k, sl in targets.spans.items() if not np.all(np.isfinite(out[sl])))
            raise CoSimulationDiverged(SubsystemDiverged(sub.name, t, f"coupling variable {k}"),
                                       config)

    def spans(self) -> list[slice]:
        """Per subsystem, the slice of the flat vector holding its inputs (in the order of its
        ``inputs``: entries are laid out subsystem by subsystem)."""
        out = []
        for j in range(len(self.subs)):
            mine = [e.slice for e in self.entries if e.dst == j]
            out.append(slice(mine[0].start, mine[-1].stop) if mine else slice(0, 0))
        return out


class Targets:
    """Outputs of subsystem ``src`` (its flat outputs, :meth:`~railcosim.cosim.subsystem.
    Subsystem.get_outputs_flat`, read by :attr:`read`) written into the coupling vector at the
    slices of ``entries``: output position :attr:`at` ``[i]`` to vector position
    :attr:`dst` ``[i]``; :attr:`spans`: each output's slice of the flat outputs."""

    def __init__(self, src: int, entries, sub):
        self.src, self.read, self.spans = src, sub.get_outputs_flat, spans(sub.outputs)
        self.dst = np.concatenate([np.arange(e.slice.start, e.slice.stop, dtype=np.int64)
                                   for e in entries] or [np.zeros(0, np.int64)])
        self.at = np.concatenate([np.arange(self.spans[e.name].start, self.spans[e.name].stop,
                                            dtype=np.int64) for e in entries]
                                 or [np.zeros(0, np.int64)])

    def __bool__(self) -> bool:
        return bool(self.dst.size)


@numba.njit(cache=True)
def _scatter(buf, dst, out, at):
    """``buf[dst] = out[at]``; whether every entry of ``out`` is finite (compiled: one call
    per gather, no temporary)."""
    for i in range(dst.size):
        buf[dst[i]] = out[at[i]]
    for v in out:
        if not math.isfinite(v):
            return False
    return True


class Extrapolation:
    """Polynomial prediction of order 0, 1 or 2 of the coupling values (module docstring),
    from a history of the last ``max(order, depth) + 1`` exchanged values (``depth``: what
    others read, e.g. Gauss–Seidel's quadratic interpolation)."""

    def __init__(self, order: int, depth: int = 0):
        if order not in (0, 1, 2):
            raise ValueError(f"extrapolation: order {order!r}; one of 0, 1, 2")
        self.order, self.depth = order, max(order, depth)
        self.times: list[float] = []
        self.values: list[np.ndarray] = []

    def reset(self, t0: float, u0: np.ndarray) -> None:
        """At rest before ``t0``: a constant history, at the spacing of the next macro step."""
        self.times = [t0] + [math.nan] * self.depth
        self.values = [u0.copy() for _ in range(self.depth + 1)]

    def push(self, t: float, u: np.ndarray) -> None:
        """Record the exchanged values ``u`` at ``t`` (most recent first; into the oldest
        record's array: no allocation)."""
        self.times = [t, *self.times[:-1]]
        oldest = self.values[-1]
        oldest[:] = u
        self.values = [oldest, *self.values[:-1]]

    def _weights(self, t_end: float) -> tuple[float, ...]:
        """Lagrange weights at ``t_end`` of the last ``order + 1`` records."""
        ts = self.times[:self.order + 1]
        for j in range(1, len(ts)):  # the constant history before the start
            if math.isnan(ts[j]):
                ts[j] = ts[j - 1] - (t_end - ts[0])
        weights = []
        for j, tj in enumerate(ts):
            w = 1.0  # the product from 1, as math.prod (loops: no generator per call)
            for m, tm in enumerate(ts):
                if m != j:
                    w *= (t_end - tm) / (tj - tm)
            weights.append(w)
        return tuple(weights)

    def predict(self, t_end: float, index: np.ndarray) -> np.ndarray:
        """Extrapolated values of the entries ``index`` at ``t_end`` (order >= 1: the master
        holds the values of order 0 itself and, without ``depth``, pushes no history)."""
        out = np.empty(len(index))
        _extrapolate(tuple(self.values[:self.order + 1]), self._weights(t_end), index,
                     out, out, 1.0, out, False)
        return out

    def rates(self, t_end: float, index: np.ndarray, u0: np.ndarray, H: float,
              rate: np.ndarray) -> None:
        """``rate[index] = (predict(t_end, index) - u0[index]) / H`` in place: the slope of
        the line from ``u0`` at the start of the macro step to the prediction at its end."""
        _extrapolate(tuple(self.values[:self.order + 1]), self._weights(t_end), index,
                     u0, rate, H, u0, True)

    def state(self) -> dict[str, np.ndarray]:
        return {"history_t": np.array(self.times),
                **{f"history/{j}": v.copy() for j, v in enumerate(self.values)}}

    def restore(self, state: dict[str, np.ndarray]) -> None:
        if "history_t" in state:
            self.times = [float(t) for t in state["history_t"]]
            self.values = [np.array(state[f"history/{j}"], float) for j in range(len(self.times))]


@numba.njit(cache=True)
def _extrapolate(values, weights, index, u0, rate, H, out, slope):
    """``p_i = sum_j weights[j] values[j][index[i]]`` (summed from 0 in the order of ``j``)
    into ``out[i]``, or with ``slope`` ``rate[index[i]] = (p_i - u0[index[i]]) / H``."""
    for i in range(index.size):
        p = 0.0
        for j in range(len(values)):
            p += weights[j] * values[j][index[i]]
        if slope:
            rate[index[i]] = (p - u0[index[i]]) / H
        else:
            out[i] = p


def parabola(t_prev: float, u_prev: np.ndarray, t: float, u0: np.ndarray, H: float,
             u1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(rate, second)`` at ``t`` of the parabola ``u0 + s rate + s^2 / 2 second`` through
    ``(t_prev, u_prev)``, ``(t, u0)``, ``(t + H, u1)``; ``t_prev`` NaN: at rest before ``t``
    (``u_prev = u0`` at ``t - H``, the constant history of :meth:`Extrapolation.reset`)."""
    h0 = H if math.isnan(t_prev) else t - t_prev
    d1, d0 = (u1 - u0) / H, (u0 - u_prev) / h0  # divided differences
    half = (d1 - d0) / (H + h0)
    return d1 - half * H, 2.0 * half
