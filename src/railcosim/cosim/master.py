"""The co-simulation master: schemes, predictors and iterations over macro steps (paper §3, Fig. 5).

Subsystems exchange coupling variables, connected by name (an input of one is the output of
the same name of exactly one other), every macro step ``H``; the values live in one flat vector
(:class:`~railcosim.cosim.coupling.Layout`).  The paper's schemes hold the inputs over
``[t, t + H]`` (zero-order hold, no iteration); here each of the three pieces is a small class:

* a **scheme** makes one pass of the subsystems over the macro step —
  :class:`Jacobi`: every subsystem steps from the values at ``t`` (every ``start_step`` issued
  before the first ``wait_step``, so subsystems in separate processes step concurrently), then
  they exchange; :class:`GaussSeidel`: in order, each with the freshest outputs of those before
  it (held at ``t + H``, or interpolated over ``[t, t + H]``: linearly with
  ``interpolation = 1``, quadratically through the previous exchange with ``2``,
  :func:`~railcosim.cosim.coupling.parabola`);
* a **predictor** (:class:`~railcosim.cosim.coupling.Extrapolation`, order 0, 1, 2) gives the
  inputs a scheme extrapolates (all for Jacobi, those from later subsystems for Gauss–Seidel);
* an **acceleration** (:mod:`~railcosim.cosim.acceleration`) iterates the macro step to its
  fixed point: the subsystems are restored (``save_state`` / ``restore_state``) and step again
  with the inputs varying linearly from ``u(t)`` to the next guess of ``u(t + H)``, until the
  residual ``max_b |G(x) - x|_b / |G(x)|_b`` over the named blocks ``b`` is below
  ``tolerance`` or ``max_iterations`` passes were made.  The static start uses it too.

Direct feed-through (X–T): the X side's force output depends on the kinematics it receives.
``feedthrough="held"`` evaluates it with the kinematics held over the last macro step (outputs
are all read before any input is set); ``"exchange"`` first passes the partner's kinematics at
the exchange time, then evaluates the force.  The two coincide for Gauss–Seidel and for X–X.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import CoSimulationDiverged, SubsystemDiverged
from .acceleration import IQNILS, Acceleration, Aitken
from .coupling import Extrapolation, Layout, parabola
from .subsystem import StepReport, Subsystem

SCHEMES = ("jacobi", "gauss_seidel")
FEEDTHROUGH = ("held", "exchange")


@dataclass(slots=True)
class MacroReport:
    t: float
    reports: list[StepReport] = field(default_factory=list)
    iterations: int = 1
    residual: float = 0.0


class Scheme:
    """One pass of the subsystems over a macro step; :attr:`iterated` are the entries it takes
    as a guess (extrapolated, iterated), the others it passes on within the pass."""

    def __init__(self, master: "Master"):
        self.m = master
        self.iterated = list(master.layout.entries)

    def pass_(self, t: float, H: float, rates: bool) -> list[StepReport]:
        """Step every subsystem from ``t`` to ``t + H`` and exchange; with ``rates`` the
        iterated inputs vary as ``u0 + s * rate`` (the master's buffers)."""
        raise NotImplementedError


class Jacobi(Scheme):
    def __init__(self, master):
        super().__init__(master)
        subs = master.subs
        # start_step/wait_step only where they can overlap (overridden: another process)
        self._local = [s.do_step if type(s).start_step is Subsystem.start_step else None
                       for s in subs]
        self._remote = [i for i, f in enumerate(self._local) if f is None]
        self._held = master.feedthrough == "held"

    def pass_(self, t, H, rates):
        m, subs = self.m, self.m.subs
        if rates:
            for sub, u0, r in zip(subs, m.u0_flat, m.rate_flat, strict=False):
                sub.set_inputs_flat(u0, r)
        remote = self._remote
        if remote:
            for i in remote:  # all steps under way (concurrent when remote) before any wait
                subs[i].start_step(t, H)
            reports = [None if f is None else f(t, H)
                       for f in self._local]  # the in-process ones meanwhile
            for i in remote:
                reports[i] = subs[i].wait_step()
        else:
            reports = [f(t, H) for f in self._local]
        if self._held:
            for i in range(len(subs)):
                m.gather(i, t + H)
            for sub, u in zip(subs, m.u_flat, strict=False):
                sub.set_inputs_flat(u)
        else:
            m.exchange(t + H)
        return reports


class GaussSeidel(Scheme):
    """In order; the inputs from later subsystems are the guess (``iterated``)."""

    feedback = True

    def __init__(self, master, interpolation: int = 0):
        super().__init__(master)
        lay = master.layout
        self.interpolation = interpolation
        self.iterated = [e for e in lay.entries if e.src > e.dst]
        self._fwd = master.forward
        self._back = [b for b in master.backward if b]
        self._receivers = [(master.subs[j].set_inputs_flat, master.u_flat[j])
                           for j in sorted({e.dst for e in self.iterated})]
        self._fresh = [lay.index([e for e in lay.entries if e.dst == j and e.src < j])
                       for j in range(len(master.subs))]

    def pass_(self, t, H, rates):
        m, subs = self.m, self.m.subs
        gather, u, config, end = m.layout.gather, m.u, m.config, t + H
        reports = []
        for j, sub in enumerate(subs):
            if self.interpolation == 2 and j:  # through u(t - H'), u(t), the fresh u(t + H)
                f, p = self._fresh[j], m.predictor
                m.rate[f], m.second[f] = parabola(p.times[1], p.values[1][f], t, m.u0[f], H,
                                                  m.u[f])
                sub.set_inputs_flat(m.u0_flat[j], m.rate_flat[j], m.second_flat[j])
            elif self.interpolation and j:  # from u(t) to the fresh value at t + H
                f = self._fresh[j]
                m.rate[f] = (m.u[f] - m.u0[f]) / H
                sub.set_inputs_flat(m.u0_flat[j], m.rate_flat[j])
            elif rates:
                sub.set_inputs_flat(m.u_flat[j], m.rate_flat[j])
            elif j:
                sub.set_inputs_flat(m.u_flat[j])
            reports.append(sub.do_step(t, H))
            if self._fwd[j]:
                gather(u, self._fwd[j], end, config)
        if self.feedback:
            for targets in self._back:
                gather(u, targets, end, config)
            for set_inputs, values in self._receivers:
                set_inputs(values)
        return reports


class OneWayScheme(GaussSeidel):
    """Gauss–Seidel without feedback, the second subsystem's inputs interpolated."""

    feedback = False

    def __init__(self, master):
        super().__init__(master, interpolation=1)
        self.iterated = []


class Master:
    """Drive ``subsystems`` (connected by input/output names) with a scheme.

    Parameters
    ----------
    subsystems : list
        For Gauss–Seidel the order of integration.
    scheme : "jacobi" | "gauss_seidel"
    feedthrough : "held" | "exchange"
    config : str
        Description used in divergence messages (scheme, split, type, H).
    extrapolation : 0 | 1 | 2
        Order of the prediction of the extrapolated inputs (:mod:`.coupling`).
    interpolation : 0 | 1 | 2
        Gauss–Seidel: the later subsystems receive the earlier ones' outputs held at ``t + H``
        (0), varying linearly over ``[t, t + H]`` (1) or quadratically, through the previous
        exchange too (2: the receiving subsystems' ``input_order`` must be 2).  Iterated
        (``max_iterations > 1``) at least 1: the passes then converge to the fixed point
        iterated Jacobi reaches (inputs linear over the step on every side), not to that of
        inputs held at ``t + H`` (first order in H: 7x the contact-force error on the Fig. 8
        case).  :attr:`interpolation` is the order used.
    max_iterations, tolerance, acceleration :
        Passes per macro step (1: the explicit scheme), relative tolerance of the residual,
        the :class:`~railcosim.cosim.acceleration.Acceleration` (default IQN-ILS).
    """

    def __init__(self, subsystems: list[Subsystem], scheme: str = "jacobi",
                 feedthrough: str = "exchange", config: str = "", *, extrapolation: int = 0,
                 interpolation: int = 0, max_iterations: int = 1, tolerance: float = 1e-8,
                 acceleration: Acceleration | None = None):
        if scheme not in SCHEMES:
            raise ValueError(f"scheme: unknown {scheme!r}; one of {SCHEMES}")
        if feedthrough not in FEEDTHROUGH:
            raise ValueError(f"feedthrough: unknown {feedthrough!r}; one of {FEEDTHROUGH}")
        if interpolation not in (0, 1, 2):
            raise ValueError(f"interpolation: {interpolation!r}; one of 0, 1, 2")
        if max_iterations < 1:
            raise ValueError(f"max_iterations: {max_iterations!r}; allowed >= 1")
        if len(subsystems) < 2:
            raise ValueError("the master couples at least two subsystems")
        if max_iterations > 1 and scheme == "gauss_seidel":
            interpolation = max(interpolation, 1)
        self.subs = subsystems
        self.scheme, self.feedthrough, self.config = scheme, feedthrough, config
        self.interpolation = interpolation
        self.layout = lay = Layout(subsystems)
        n = range(len(subsystems))
        self._targets = [lay.targets(i) for i in n]
        # the outputs towards later / earlier subsystems (Gauss-Seidel, the static start)
        self.forward = [lay.targets(j, [e for e in lay.by_src[j] if e.dst > j]) for j in n]
        self.backward = [lay.targets(j, [e for e in lay.by_src[j] if e.dst < j]) for j in n]
        self.u, self.u0, self.rate, self.second = (lay.buffer() for _ in range(4))
        self.u_views = lay.views(self.u)  # name -> view, per subsystem
        spans = lay.spans()  # each subsystem's inputs as one slice (the per-step calls)
        self.u_flat, self.u0_flat, self.rate_flat, self.second_flat = (
            [b[sl] for sl in spans] for b in (self.u, self.u0, self.rate, self.second))
        self.predictor = Extrapolation(extrapolation, depth=1 if interpolation == 2 else 0)
        self.max_iterations, self.tolerance = int(max_iterations), float(tolerance)
        self.acceleration = acceleration or IQNILS()
        self._scheme = self._make_scheme(interpolation)
        if interpolation == 2 and scheme == "gauss_seidel":
            self._check_input_order()
        # u(t) kept for rates (predictor, iterations, interpolation): not by the paper's schemes
        self._keep_u0 = max_iterations > 1 or extrapolation or interpolation
        self._it = lay.index(self._scheme.iterated)
        self._blocks = lay.blocks(self._scheme.iterated)
        subs = subsystems
        # the "exchange" feed-through: every output without feed-through (kinematics) before
        # those with it (the forces of held elements), per output: a subsystem may have both
        # (the split in three's track: the contact's rail kinematics, the ballast's forces);
        # each group with its receivers
        self._exchange = [(lay.targets(i, es), [(subs[j].set_inputs_flat, self.u_flat[j])
                                                for j in sorted({e.dst for e in es})])
                          for through in (False, True) for i, sub in enumerate(subs)
                          if (es := [e for e in lay.by_src[i]
                                     if (e.name in sub.feedthrough) == through])]
        self.t = 0.0

    def _make_scheme(self, interpolation: int) -> Scheme:
        if self.scheme == "jacobi":
            return Jacobi(self)
        return GaussSeidel(self, interpolation)

    def _check_input_order(self) -> None:
        """Quadratic interpolation needs receivers that take second derivatives."""
        for e in self.layout.entries:
            if e.src < e.dst and self.subs[e.dst].input_order < 2:
                raise ValueError(f"interpolation: 2 needs second-order inputs; "
                                 f"{self.subs[e.dst].name} takes linear ones only")

    # -- helpers -----------------------------------------------------------------------------
    def gather(self, src: int, t: float, targets=None) -> None:
        """The outputs of ``src`` at ``t`` into the coupling vector (checked finite), at
        ``targets`` (:class:`~railcosim.cosim.coupling.Targets`; default: all its entries)."""
        if targets is None:
            targets = self._targets[src]
        if targets:
            self.layout.gather(self.u, targets, t, self.config)

    def exchange(self, t: float) -> None:
        """Every subsystem's outputs at ``t`` passed on, kinematics first, then the forces
        that depend on them (the ``"exchange"`` feed-through)."""
        gather, u, config = self.layout.gather, self.u, self.config
        for targets, receivers in self._exchange:
            gather(u, targets, t, config)
            for set_inputs, values in receivers:
                set_inputs(values)

    @staticmethod
    def _residual(r: np.ndarray, g: np.ndarray, blocks, ref=None) -> float:
        """``max_b max|r_b| / max(|g_b|, |ref_b|)`` over the blocks (relative)."""
        out = 0.0
        for b in blocks:
            size = float(np.max(np.abs(g[b])))
            if ref is not None:
                size = max(size, float(np.max(np.abs(ref[b]))))
            out = max(out, float(np.max(np.abs(r[b]))) / max(size, 1e-300))
        return out

    def _scale(self, u0: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Per block, the largest magnitude of ``u0`` and ``x`` (1 where both are zero)."""
        s = np.ones_like(x)
        for b in self._blocks:
            size = max(float(np.max(np.abs(u0[b]))), float(np.max(np.abs(x[b]))))
            s[b] = size if size > 0 else 1.0
        return s

    def _fixed_point(self, g_of, x, acc: Acceleration, maxit: int, tol: float, blocks,
                     scale=None, ref=None, restore=None):
        """Iterate ``x = g_of(x)`` with ``acc``, at most ``maxit`` passes, to the residual
        ``tol``; returns ``(passes, residual)``, the last pass's values in the vector."""
        acc.start(scale)
        for it in range(1, maxit + 1):
            if it > 1 and restore:
                restore()
            g = g_of(x)
            res = self._residual(g - x, g, blocks, ref)
            if res <= tol or it == maxit:
                break
            x = acc.next(x, g)
        acc.finish()
        return it, res

    # -- public ------------------------------------------------------------------------------
    def initialize(self, t0: float, guess: list[dict[str, np.ndarray]] | None = None,
                   states: list[np.ndarray] | None = None, tol: float = 1e-11,
                   maxit: int = 500) -> int:
        """Consistent static start.

        With ``states`` (static displacement fields of the subsystems, e.g. from the
        monolithic static solution) and matching ``guess`` inputs, the subsystems start from
        them.  Otherwise the subsystems' static equilibria are solved in order, each under the
        freshest outputs of the others, until the inputs from later subsystems agree (fixed
        point, Aitken-accelerated from ``omega = 1``), starting from ``guess``.  Returns the
        number of fixed-point passes (0 with ``states``).
        """
        self.t = float(t0)
        u, views = self.u, self.u_views
        u[:] = 0.0
        for e in self.layout.entries:
            if guess:
                u[e.slice] = guess[e.dst][e.name]
        self.predictor.reset(t0, u)
        if states is not None:
            for sub, inp, x0 in zip(self.subs, views, states, strict=False):
                sub.start_from(t0, inp, x0)
            return 0
        back = [e for e in self.layout.entries if e.src > e.dst]
        idx = self.layout.index(back)

        def statics(x):
            u[idx] = x
            for j, sub in enumerate(self.subs):
                sub.initialize(t0, views[j])
                self.gather(j, t0, self.forward[j])
            for j in range(len(self.subs)):
                self.gather(j, t0, self.backward[j])
            return u[idx].copy()

        it, res = self._fixed_point(statics, u[idx].copy(), Aitken(1.0), maxit, tol,
                                    [slice(None)])
        if res > tol:
            raise CoSimulationDiverged(SubsystemDiverged(
                "static start", t0, f"coupling fixed point not converged in {maxit} iterations",
                res), self.config)
        statics(u[idx].copy())
        for sub, inp in zip(self.subs, views, strict=False):
            sub.set_inputs(inp)
        self.predictor.reset(t0, u)
        return it

    def step(self, H: float) -> MacroReport:
        """One macro step ``t -> t + H``."""
        t, idx, order = self.t, self._it, self.predictor.order
        try:
            if self._keep_u0:
                self.u0[:] = self.u
            if self.max_iterations == 1:
                if order:  # the extrapolated line (rates written in place)
                    self.predictor.rates(t + H, idx, self.u0, H, self.rate)
                rep = MacroReport(t + H, self._scheme.pass_(t, H, order > 0))
            else:
                x = self.predictor.predict(t + H, idx) if order else self.u[idx].copy()
                rep = MacroReport(t + H, *self._iterate(t, H, x))
        except CoSimulationDiverged:
            raise
        except SubsystemDiverged as exc:
            raise CoSimulationDiverged(exc, self.config) from exc
        self.t = t + H
        if self.predictor.depth:
            self.predictor.push(self.t, self.u)
        return rep

    def _iterate(self, t: float, H: float, x: np.ndarray):
        """Passes of the scheme over ``[t, t + H]`` to the fixed point of the iterated inputs."""
        idx, saved = self._it, [s.save_state() for s in self.subs]
        reports = []

        def restore():
            for sub, z in zip(self.subs, saved, strict=False):
                sub.restore_state(z)
            self.u[:] = self.u0

        def one_pass(guess):
            self.rate[idx] = (guess - self.u0[idx]) / H
            reports[:] = self._scheme.pass_(t, H, True)
            return self.u[idx].copy()

        u0 = self.u0[idx]
        it, res = self._fixed_point(one_pass, x, self.acceleration, self.max_iterations,
                                    self.tolerance, self._blocks, self._scale(u0, x), u0,
                                    restore)
        return reports, it, res

    def save_state(self) -> dict[str, np.ndarray]:
        """The master's own state (time, the inputs each subsystem holds, the predictor's
        history) and every subsystem's
        :meth:`~railcosim.cosim.subsystem.Subsystem.save_state`, as named float arrays."""
        out = {"t": np.array([self.t])}
        for i, (sub, inputs) in enumerate(zip(self.subs, self.u_views, strict=False)):
            out[f"state/{i}"] = np.asarray(sub.save_state(), float).copy()
            out.update({f"inputs/{i}/{k}": np.array(v, float) for k, v in inputs.items()})
        if self.predictor.depth:
            out.update(self.predictor.state())
        return out

    def restore_state(self, state: dict[str, np.ndarray]) -> None:
        """Return the master and its subsystems to a :meth:`save_state` (e.g. a checkpoint)."""
        for i, sub in enumerate(self.subs):
            sub.restore_state(np.asarray(state[f"state/{i}"], float))
            for k, v in self.u_views[i].items():
                v[:] = state[f"inputs/{i}/{k}"]
        self.predictor.restore(state)
        self.t = float(state["t"][0])

    @property
    def extrapolated(self) -> list:
        """The layout entries the scheme takes as a guess (predicted, iterated): all for
        Jacobi, those from later subsystems for Gauss–Seidel."""
        return self._scheme.iterated

    def coupling_values(self) -> dict[str, np.ndarray]:
        """The inputs each subsystem holds for the next macro step (``name -> array``)."""
        return {k: v.copy() for inp in self.u_views for k, v in inp.items()}


class OneWay(Master):
    """One-way coupling, the *two-step model*: the first subsystem never hears back.

    Each macro step the first subsystem steps with its inputs at their initial values (for the
    vehicle/track: footings held at rest, i.e. the rigid foundation), then the second steps with
    the first's outputs interpolated linearly between ``t`` and ``t + H``.
    """

    def __init__(self, subsystems: list[Subsystem], config: str = ""):
        super().__init__(subsystems, "gauss_seidel", "held", config, interpolation=1)

    def _make_scheme(self, interpolation: int) -> Scheme:
        return OneWayScheme(self)

    def initialize(self, t0: float, guess: list[dict[str, np.ndarray]], states=None,
                   tol: float = 1e-11, maxit: int = 500) -> int:
        """Statics in sequence: the first under its initial inputs (``guess[0]``), the second
        under its outputs."""
        self.t = float(t0)
        for e in self.layout.entries:
            self.u[e.slice] = guess[e.dst][e.name]
        self.subs[0].initialize(t0, self.u_views[0])
        self.gather(0, t0)
        self.subs[1].initialize(t0, self.u_views[1])
        self.predictor.reset(t0, self.u)
        return 1
