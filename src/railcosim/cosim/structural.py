"""A vehicle/track subsystem: part of a :class:`System` integrated by Newmark micro-steps.

Coupling variables of a cut group ``g`` (``contact``, ``railpad`` or ``ballast``), one entry per
cut element, named by the tip (``a`` upper, ``b`` lower end of the element) they describe:

* ``g.a.x`` / ``g.b.x`` — tip displacement (m, down), ``g.a.v`` / ``g.b.v`` — tip velocity
  (m/s, exchanged when the group has damping); for the contact, ``a`` is the wheel and ``b``
  the rail under it (Hermite interpolation at the moving contact point);
* ``g.force`` — element force (N, compression positive).

A side with role ``X`` receives the partner tip's kinematics and holds the elements; a side with
role ``T`` receives their force.  An ``X`` side whose partner is ``T`` outputs the force, which
depends on its current inputs (direct feed-through, see :mod:`railcosim.cosim.master`).
"""
from __future__ import annotations

import numba
import numpy as np
import scipy.sparse as sp

from ..errors import SubsystemDiverged
from ..integrate.newmark import (
    IntegrationError,
    Newmark,
    compiled,
    contact_vector,
    static_equilibrium,
)
from ..integrate.newmark_kernel import CF_P0, CF_P1, contact_geometry
from ..integrate.packed import Packed
from ..model.assembly import assemble
from ..model.system import System, hertz_force
from .subsystem import Coordinate, Recording, StepReport, Subsystem, Variable, spans

ENERGY_CHECK_EVERY = 64  # macro steps between kinetic-energy checks


@numba.njit(cache=True)
def _csr_matvec(p):
    """out = A x for A in CSR arrays (compiled: no per-call overhead of a scipy product);
    ``p``: :class:`~railcosim.integrate.packed.Packed` ``(indptr, indices, data, x, out)``."""
    indptr, indices, data, x, out = p.args
    for i in range(out.size):
        acc = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            acc += data[k] * x[indices[k]]
        out[i] = acc


@numba.njit(cache=True)
def _spring_loads(p, first):
    """Loads ``f0 + f1 tau`` of cut spring-dampers: ``f0 += V (k x + d v)`` and
    ``f1 += V (k xr + d vr)`` (element forces, N and N/s, spread onto the DOFs by the CSR
    arrays of V (n_dofs, n_elements)); the ``first`` cut starts them from ``f0 = load``,
    ``f1 = 0``.  ``p``: ``(indptr, indices, data, k, d, x, v, xr, vr, load, f0, f1)``."""
    indptr, indices, data, k, d, x, v, xr, vr, load, f0, f1 = p.args
    if first:
        for i in range(f0.size):
            f0[i] = load[i]
            f1[i] = 0.0
    for i in range(f0.size):
        a0 = 0.0
        a1 = 0.0
        for j in range(indptr[i], indptr[i + 1]):
            e = indices[j]
            a0 += data[j] * (k[e] * x[e] + d[e] * v[e])
            a1 += data[j] * (k[e] * xr[e] + d[e] * vr[e])
        f0[i] += a0
        f1[i] += a1


@numba.njit(cache=True)
def _spring_forces(p):
    """Forces (N) of cut spring-dampers: ``k delta + d sign (V^T v - v_in)`` with
    ``delta = sign (V^T x - x_in)`` (``V^T`` in CSR arrays; without ``damped`` ``k delta``);
    ``p``: ``(indptr, indices, data, x, v, x_in, v_in, k, d, sign, damped, out)``."""
    indptr, indices, data, x, v, x_in, v_in, k, d, sign, damped, out = p.args
    for i in range(out.size):
        tx = 0.0
        tv = 0.0
        for j in range(indptr[i], indptr[i + 1]):
            tx += data[j] * x[indices[j]]
            tv += data[j] * v[indices[j]]
        f = k[i] * (sign * (tx - x_in[i]))
        if damped:
            f = f + d[i] * sign * (tv - v_in[i])
        out[i] = f


@numba.njit(cache=True)
def _inputs_at(p, tau, s, quadratic, apply):
    """Inputs ``tau`` s after they were set (rows of ``given``: values ``u``, rates ``r``,
    second derivatives ``c``) into the rows of ``at``: ``now = u + r tau`` and ``rate = r``,
    or with ``quadratic`` ``now = u + tau (r + tau / 2 c)`` and the slope ``rate = r + c s``
    at ``s``; with ``apply``, entries ``contacts[0]`` of them are the prescribed ends of the
    contacts ``contacts[1]`` (rows ``CF_P0``, ``CF_P1`` of the integrator's ``cf``).
    ``p``: ``(given, at, contacts, cf)``."""
    given, at, contacts, cf = p.args
    u, r, c, now, rate = given[0], given[1], given[2], at[0], at[1]
    if quadratic:
        h = tau / 2
        for i in range(u.size):
            now[i] = u[i] + tau * (r[i] + h * c[i])
            rate[i] = r[i] + c[i] * s
    else:
        for i in range(u.size):
            now[i] = u[i] + r[i] * tau
            rate[i] = r[i]
    if apply:
        for i in range(contacts.shape[1]):
            cf[CF_P0, contacts[1, i]] = now[contacts[0, i]]
            cf[CF_P1, contacts[1, i]] = rate[contacts[0, i]]


@numba.njit(cache=True)
def _contact_outputs(p, t):
    """Displacement (m) of the own tips of the contacts ``cuts`` at ``t`` into ``out``: the
    wheel DOFs ``wheels`` when given, else the rail under the wheels (Hermite interpolation,
    the kernel's geometry); with ``force`` instead their Hertz forces (N)
    ``hertz max(delta, 0)^1.5``, ``delta = sign (own - other)`` (m).  Returns -1, or the
    position in ``cuts`` of a wheel off the rail.  ``p``: ``(x, wheels, rail_dofs, c_x0,
    c_speed, rail_x0, rail_L, cuts, other, sign, hertz, force, out)``."""
    x, wheels, rail_dofs, c_x0, c_speed, rail_x0, rail_L, cuts, other, sign, hertz, force, out = \
        p.args
    if wheels.size:
        for j in range(wheels.size):
            out[j] = x[wheels[j]]
    else:
        N = np.empty(4)
        for j in range(cuts.size):
            e = contact_geometry(cuts[j], t, c_x0, c_speed, rail_x0, rail_L, rail_dofs.shape[0],
                                 N)
            if e < 0:
                return j
            d = rail_dofs[e]
            out[j] = N[0] * x[d[0]] + N[1] * x[d[1]] + N[2] * x[d[2]] + N[3] * x[d[3]]
    if force:
        for j in range(out.size):
            out[j] = hertz_force(hertz[j], sign * (out[j] - other[j]))
    return -1


class TipMatrix:
    """The tip vectors of the cut spring-dampers as the columns of V (n_dofs, n_elements), as
    CSR arrays: :attr:`v` of V (``V f`` loads the DOFs with element forces), :attr:`vt` of
    V^T (``V^T x`` reads the tips)."""

    def __init__(self, V):
        V = sp.csr_matrix(V)
        self.v = (V.indptr, V.indices, V.data)
        Vt = V.T.tocsr()
        self.vt = (Vt.indptr, Vt.indices, Vt.data)


_QUANTITIES = (("displacement", "m", "rad"), ("velocity", "m/s", "rad/s"),
               ("acceleration", "m/s^2", "rad/s^2"))


def _element_forces(system: System, s) -> dict[str, tuple[np.ndarray, sp.csr_matrix]]:
    """``group -> (entries of [x, v, a], B)`` for the railpads and the ballast held whole by
    ``s`` (every element's tips inside or on the ground): the forces are ``B @ state[entries]``."""
    out = {}
    for group in ("railpad", "ballast"):
        els = sorted(system.spring_group(group), key=lambda e: e.index)
        tips = [(t, sign) for e in els for t, sign in ((e.a, 1.0), (e.b, -1.0))]
        if not els or not all(t.part is None or s.has(t.part) for t, _ in tips):
            continue
        rows, cols, vals = [], [], []
        for i, e in enumerate(els):
            for tip, sign in ((e.a, 1.0), (e.b, -1.0)):
                if tip.part is None:
                    continue
                for q, c in zip(tip.dofs, tip.coef, strict=True):
                    dof = int(s.dofs(tip.part)[q])
                    rows += [i, i]
                    cols += [dof, s.n + dof]  # x and v entries of the stacked state
                    vals += [sign * c * e.stiffness, sign * c * e.damping]
        entries, inverse = np.unique(cols, return_inverse=True)
        out[group] = (entries, sp.csr_matrix((vals, (rows, inverse)),
                                             shape=(len(els), len(entries))))
    return out


class StructureRecording:
    """The standard variables of a vehicle/track structure ``s`` (parts of ``system``).

    Series: ``contact_force`` (N, compression positive) and ``contact_compression`` (m) where
    the structure evaluates the Hertz contacts (``contacts``), ``wheel_position`` (m along the
    rail), ``wheel_displacement`` and ``vehicle_displacement`` (m, rad for the pitch),
    ``sleeper_displacement`` (m) of the ``sleepers`` (indices; None: all) along
    ``recorded_sleeper``; with ``velocities`` / ``accelerations`` the same as ``*_velocity``
    (m/s) / ``*_acceleration`` (m/s^2); with ``element_forces`` ``railpad_force`` /
    ``ballast_force`` (N, compression positive: ``k (x_a - x_b) + d (v_a - v_b)``, ``a`` the
    upper tip) of the groups held whole.  Snapshots: ``rail_deflection`` at the rail nodes and
    ``sleeper_deflection`` (m).  Displacements are positive downward from the unloaded
    geometry.  The series need the entries :attr:`dofs` of the stacked state ``[x, v, a]``
    only, so the monolithic run's compiled loop records just those.
    """

    def __init__(self, system: System, s, contacts: bool, sleepers=None,
                 velocities: bool = False, accelerations: bool = False,
                 element_forces: bool = False):
        coords, series, snaps = [], [], []
        self.contacts = contacts and len(s.contacts) > 0
        sel = {}
        if s.has("vehicle"):
            sel["vehicle"] = s.dofs("vehicle")
        if s.has("sleepers"):
            every = np.arange(system.parts["sleepers"].n)
            self._sleeper_index = every if sleepers is None else np.asarray(sleepers, int)
            sel["sleepers"] = s.dofs("sleepers")[self._sleeper_index]
        wanted = (True, velocities, accelerations)
        quantities = [q for q, on in zip(_QUANTITIES, wanted, strict=True) if on]
        blocks = [(q, p, s.n * k + sel[p]) for k, q in enumerate(_QUANTITIES)
                  if q in quantities for p in sel]
        self._forces = _element_forces(system, s) if element_forces else {}
        blocks += [(("force", "", ""), g, d) for g, (d, _) in self._forces.items()]
        self.dofs = np.concatenate([d for *_, d in blocks]) if blocks else np.zeros(0, int)
        pos = np.cumsum([0] + [len(d) for *_, d in blocks])
        self._slices = {(q[0], p): slice(pos[i], pos[i + 1]) for i, (q, p, _) in enumerate(blocks)}
        self._rail = s.dofs("rail")[0::2] if s.has("rail") else None
        self._sleepers = s.dofs("sleepers") if s.has("sleepers") else None
        self._x0 = np.array([c.x0 for c in system.contacts])
        self._speed = np.array([c.speed for c in system.contacts])
        self.positions = self.contacts or s.has("vehicle")
        if self.positions:
            coords.append(Coordinate("contact", np.arange(len(system.contacts)), "1",
                                     "wheel/contact index"))
            series.append(Variable("wheel_position", ("contact",), "m",
                                   "position of the wheel (contact point) along the rail"))
        if self.contacts:
            series += [Variable("contact_force", ("contact",), "N", "wheel/rail contact force",
                                {"positive": "compression"}),
                       Variable("contact_compression", ("contact",), "m", "Hertz compression",
                                {"positive": "compression"})]
        if s.has("vehicle"):
            veh = system.parts["vehicle"]
            self._wheels = np.array([c.wheel.dofs[0] for c in system.contacts], int)
            coords.append(Coordinate("vehicle_dof", np.array(veh.labels), "1",
                                     "vehicle degree of freedom"))
            for q, unit, rot in quantities:
                series += [Variable(f"wheel_{q}", ("contact",), unit, f"wheel vertical {q}",
                                    {"positive": "down"}),
                           Variable(f"vehicle_{q}", ("vehicle_dof",), f"{unit} ({rot} for pitch)",
                                    f"vehicle DOFs: {q}",
                                    {"positive": "down (pitch: nose down)"})]
        if s.has("sleepers"):
            coords += [Coordinate("sleeper", every, "1", "sleeper index"),
                       Coordinate("recorded_sleeper", self._sleeper_index, "1",
                                  "index of a recorded sleeper (output.sleepers)")]
            series += [Variable(f"sleeper_{q}", ("recorded_sleeper",), unit, f"sleeper {q}",
                                {"positive": "down"}) for q, unit, _ in quantities]
            snaps.append(Variable("sleeper_deflection", ("sleeper",), "m",
                                  "sleeper deflections", {"positive": "down"}))
        if s.has("rail"):
            coords.append(Coordinate("x", system.rails["rail"].x_nodes, "m",
                                     "position of the rail nodes along the track"))
            snaps.append(Variable("rail_deflection", ("x",), "m",
                                  "rail deflection along the track", {"positive": "down"}))
        if self._forces and "sleeper" not in [c.name for c in coords]:
            coords.append(Coordinate("sleeper", np.arange(system.parts["sleepers"].n), "1",
                                     "sleeper index"))
        series += [Variable(f"{g}_force", ("sleeper",), "N", f"{g} force",
                            {"positive": "compression"}) for g in self._forces]
        self.declaration = Recording(tuple(coords), tuple(series), tuple(snaps))

    def series(self, t, xd: np.ndarray, force: np.ndarray, compression: np.ndarray) -> dict:
        """Series values at the times ``t`` (a number or an array) from the recorded entries
        ``xd = [x, v, a][..., dofs]`` (one row or a block of rows) and the contact forces and
        compressions."""
        out = {}
        if self.positions:
            t = np.asarray(t, float)
            out["wheel_position"] = self._x0 + self._speed * (t if t.ndim == 0 else t[:, None])
        if self.contacts:
            out["contact_force"], out["contact_compression"] = force, compression
        for (q, part), sl in self._slices.items():
            if q == "force":
                out[f"{part}_force"] = xd[..., sl] @ self._forces[part][1].T
            elif part == "vehicle":
                out[f"vehicle_{q}"] = xd[..., sl]
                out[f"wheel_{q}"] = xd[..., sl][..., self._wheels]
            else:
                out[f"sleeper_{q}"] = xd[..., sl]
        return out

    def snapshot(self, x: np.ndarray) -> dict:
        """Snapshot values from the full displacement vector ``x``."""
        out = {}
        if self._rail is not None:
            out["rail_deflection"] = x[self._rail]
        if self._sleepers is not None:
            out["sleeper_deflection"] = x[self._sleepers]
        return out


class Cut:
    """The coupling variables of one cut group ``group`` of the structure ``s`` (module
    docstring): ``role`` is what this side receives, ``partner_role`` what the other side does."""

    def __init__(self, name: str, s, group: str, role: str, partner_role: str):
        if role == "T" and partner_role == "T":
            raise ValueError("coupling: both sides cannot receive forces (T-T)")
        self.group, self.role, self.partner_role = group, role, partner_role
        if group == "contact":
            self.cut_contacts = [i for i, cc in enumerate(s.contacts)
                                 if (cc.wheel >= 0) != cc.rail]
            if not self.cut_contacts:
                raise ValueError(f"{name}: no contact is cut by these parts")
            self.own = "a" if s.contacts[self.cut_contacts[0]].wheel >= 0 else "b"
            n_el, damped = len(self.cut_contacts), False
            self._hertz = np.array([s.contacts[i].contact.hertz_constant
                                    for i in self.cut_contacts])
            self._cut = np.array(self.cut_contacts, np.int64)
            self._wheels = np.array([s.contacts[i].wheel for i in self.cut_contacts], np.int64)
        else:
            springs = sorted((c for c in s.cut_springs if c.element.group == group),
                             key=lambda c: c.element.index)
            if not springs:
                raise ValueError(f"{name}: no '{group}' element is cut by these parts")
            self.own = springs[0].own
            n_el = len(springs)
            self.V = TipMatrix(sp.csr_matrix(  # sparse: linear in the number of elements
                (np.concatenate([c.coef for c in springs]),
                 (np.concatenate([c.dofs for c in springs]),
                  np.repeat(np.arange(n_el), [len(c.dofs) for c in springs]))),
                shape=(s.n, n_el)))
            self.k = np.array([c.element.stiffness for c in springs])
            self.d = np.array([c.element.damping for c in springs])
            damped = bool(np.any(self.d > 0))
        self.n_el, self.damped = n_el, damped
        self.partner = partner = "b" if self.own == "a" else "a"
        kin = ("x", "v") if damped else ("x",)
        self.inputs = ({f"{group}.{partner}.{q}": n_el for q in kin} if role == "X"
                       else {f"{group}.force": n_el})
        self.outputs = ({f"{group}.{self.own}.{q}": n_el for q in kin} if partner_role == "X"
                        else {f"{group}.force": n_el})

    def bind(self, integ, s, now: dict, rate: dict, out: dict) -> None:
        """Bind the integrator ``integ`` of the structure ``s`` and the subsystem's buffers
        ``now`` / ``rate`` (``name -> view``: the inputs at the integrator's time and their
        rates, filled before each :meth:`apply` and :meth:`write_outputs`) and ``out`` (the
        views its outputs are written into) once: the per-step calls then reach compiled code
        with no look-up."""
        g, zeros, names = self.group, np.zeros(self.n_el), list(self.outputs)
        tip = f"{g}.{self.partner}"
        x_in = now.get(f"{tip}.x")
        v_in = now.get(f"{tip}.v", zeros)
        sign = 1.0 if self.own == "a" else -1.0  # delta = tip_a - tip_b
        self._integ = integ
        if g == "contact":
            wheels = self._wheels if self.own == "a" else np.zeros(0, np.int64)
            p = Packed((integ.x, wheels, s.rail_dofs, integ.c_x0, integ.c_speed, s.rail_x0,
                        s.rail_L, self._cut, x_in if x_in is not None else zeros, sign,
                        self._hertz, self.partner_role == "T", out[names[0]]))
            self._contact = (compiled(_contact_outputs, (p, 0.0)), p)
            self.write_outputs = self._write_contact
            return
        if self.role == "X":
            k, d = self.k, self.d
            terms = (x_in, v_in, rate[f"{tip}.x"], rate.get(f"{tip}.v", zeros))
        else:  # the partner's element forces, compression positive: -sign f on own tips
            k, d = np.full(self.n_el, -sign), zeros
            terms = (now[f"{g}.force"], zeros, rate[f"{g}.force"], zeros)
        self._load_args = Packed((*self.V.v, k, d, *terms, s.load, integ.f0, integ.f1))
        self._loads = compiled(_spring_loads, (self._load_args, False))
        if self.partner_role == "T":  # the spring-dampers' forces from the inputs now
            p = Packed((*self.V.vt, integ.x, integ.v, x_in if x_in is not None else zeros,
                        v_in, self.k, self.d, sign, self.damped, out[f"{g}.force"]))
            kernel = compiled(_spring_forces, (p,))
            self.write_outputs = lambda: kernel(p)
        else:  # the own tips' displacements (m) and velocities (m/s): V^T x, V^T v
            reads = [Packed((*self.V.vt, y, out[k])) for y, k in zip((integ.x, integ.v), names,
                                                                    strict=False)]
            read = compiled(_csr_matvec, reads[:1])

            def write_outputs():
                for r in reads:
                    read(r)
            self.write_outputs = write_outputs

    @property
    def held_input(self) -> str:
        """The input a contact cut prescribes to its contacts (the partner's end or force)."""
        return f"{self.group}.{self.partner}.x" if self.role == "X" else f"{self.group}.force"

    def apply(self, first: bool) -> None:
        """A spring group's bound inputs and rates added to the loads ``f0 + f1 tau``, which
        the ``first`` group starts from the structure's loads (a contact's inputs are its
        prescribed ends, :func:`_inputs_at`)."""
        self._loads(self._load_args, first)

    def _write_contact(self) -> None:
        """The contact cut's outputs now: the own tips' displacements (m) or, towards a T
        side, the Hertz forces (N)."""
        kernel, p = self._contact
        t = self._integ.t
        off = kernel(p, t)
        if off >= 0:
            raise ValueError(f"contact {self.cut_contacts[off]} is off the rail at t = "
                             f"{t:.7g} s")


class StructuralSubsystem(Subsystem):
    """Parts of ``system`` with the elements of ``group`` (and of ``cuts``) cut.

    Parameters
    ----------
    role, partner_role : "X" or "T"
        What this side and the other side receive.
    start : array or None
        Static displacement field (own DOF order, :meth:`labels`) that :meth:`initialize`
        starts from whatever the inputs (a part of the monolithic static state); None: the
        static equilibrium under the inputs.
    record : dict
        Keyword arguments of :class:`StructureRecording` (``sleepers``, ``velocities``, ...).
    cuts : tuple of (group, role, partner_role)
        Further cut groups, towards other subsystems (a track between vehicle and soil).
    integrator : dict
        Keyword arguments of :class:`~railcosim.integrate.newmark.Newmark` (``dt_max``, ...).

    Inputs vary up to quadratically over a macro step (:attr:`input_order` 2); a quadratic
    one is passed to the integrator as its chord over each micro-step, so that Newmark meets
    it exactly at every step end.
    """

    input_order = 2

    def __init__(self, name: str, system: System, parts: tuple[str, ...], group: str,
                 role: str, partner_role: str, start: np.ndarray | None = None,
                 record: dict | None = None, cuts: tuple = (), **integrator):
        self.name = name
        all_cuts = ((group, role, partner_role), *cuts)
        roles = {g: r for g, r, _ in all_cuts}
        self.s = s = assemble(system, list(parts), roles)
        self.integ = Newmark(s, **integrator)
        self.cuts = [Cut(name, s, *c) for c in all_cuts]
        self.inputs = {k: n for c in self.cuts for k, n in c.inputs.items()}
        self.outputs = {k: n for c in self.cuts for k, n in c.outputs.items()}
        self.feedthrough = tuple(k for k in self.outputs if k.endswith(".force"))
        self._springs = [c for c in self.cuts if c.group != "contact"]
        self._feeds = any(c.partner_role == "T" for c in self.cuts)
        # the inputs as set (values, rates, second derivatives) and at the integrator's time
        # (values, rates), the outputs: flat buffers, each seen by name through views bound once
        self._set, self._at = np.zeros((3, sum(self.inputs.values()))), np.zeros((2, sum(
            self.inputs.values())))
        self._out = np.zeros(sum(self.outputs.values()))
        self._out_spans = spans(self.outputs)
        now, rate = (self._views(b, self.inputs) for b in self._at)
        out = self._views(self._out, self.outputs)
        for cut in self.cuts:
            cut.bind(self.integ, s, now, rate, out)
        self._writers = [c.write_outputs for c in self.cuts]
        in_spans = spans(self.inputs)
        contacts = [c for c in self.cuts if c.group == "contact"]
        src = [in_spans[c.held_input].start + j for c in contacts for j in range(c.n_el)]
        dst = [i for c in contacts for i in c.cut_contacts]
        pairs = np.array([src, dst], np.int64).reshape(2, len(src))
        self._at_args = Packed((self._set, self._at, pairs, self.integ.cf))
        self._inputs_at = compiled(_inputs_at, (self._at_args, 0.0, 0.0, False, False))
        self._quadratic = False
        self._zero = [True, True]  # rates, second derivatives known zero (fills skipped)
        self._t_set = self._t_applied = 0.0
        self._t_now = np.nan  # the time of the inputs in ``_at[0]``
        self._calls = 0
        self.start = None if start is None else np.array(start, float)
        # X-T: the contact force of the X side (the T side receives it), both sides in X-X
        self._recording = StructureRecording(system, s, bool(np.all(self.integ.c_mode == 0)),
                                             **(record or {}))

    @staticmethod
    def _views(buf: np.ndarray, sizes: dict[str, int]) -> dict[str, np.ndarray]:
        """``name -> view`` of a flat buffer of arrays of ``sizes`` (in their order)."""
        return {k: buf[sl] for k, sl in spans(sizes).items()}

    # -- inputs ------------------------------------------------------------------------------
    def set_inputs(self, values, rates=None, second=None) -> None:
        flat = [None if d is None else np.concatenate([np.ravel(d[k]) for k in self.inputs])
                for d in (values, rates, second)]
        self.set_inputs_flat(*flat)

    def set_inputs_flat(self, values, rates=None, second=None) -> None:
        given = self._set
        given[0] = values  # in place: no per-step allocation
        if rates is not None or second is not None or self._zero != [True, True]:
            for i, extra in ((1, rates), (2, second)):
                if extra is not None:
                    given[i] = extra
                    self._zero[i - 1] = False
                elif not self._zero[i - 1]:
                    given[i].fill(0.0)
                    self._zero[i - 1] = True
            self._quadratic = second is not None and bool(np.any(given[2]))
        self._t_set = self.integ.t
        self._inputs_now(0.0, True)

    def _inputs_now(self, h: float = 0.0, apply: bool = False) -> None:
        """The bound buffers of the inputs and rates at the integrator's time (a quadratic
        input's rate: the chord's slope over the next ``h`` s); with ``apply`` also the
        integrator's loads and prescribed contact ends from them (the kernel ramps them from
        the start of each ``advance``; over the next ``h`` s, the chord of a quadratic input)."""
        tau = (t := self.integ.t) - self._t_set
        self._t_now = t
        self._inputs_at(self._at_args, tau, tau + h / 2, self._quadratic, apply)
        if apply:
            self._t_applied = t
            for i, cut in enumerate(self._springs):  # the spring groups add to the loads
                cut.apply(i == 0)

    # -- outputs -----------------------------------------------------------------------------
    def get_outputs(self) -> dict[str, np.ndarray]:
        flat = self.get_outputs_flat()
        return {k: flat[sl].copy() for k, sl in self._out_spans.items()}

    def get_outputs_flat(self) -> np.ndarray:
        """The outputs in the subsystem's own buffer (valid until the next call)."""
        if self._feeds and self._t_now != self.integ.t:  # forces from the inputs now
            self._inputs_now()
        for write in self._writers:
            write()
        return self._out

    # -- integration -------------------------------------------------------------------------
    def initialize(self, t0: float, inputs) -> None:
        self.integ.t = float(t0)
        self.set_inputs(inputs)
        x = self.start
        if x is None:
            x, _ = static_equilibrium(self.s, self.integ.f0, self.integ.c_p0, t0)
        self.start_from(t0, inputs, x)

    def start_from(self, t0: float, inputs, x0: np.ndarray) -> None:
        integ, n = self.integ, self.s.n
        integ.t = float(t0)
        self.set_inputs(inputs)
        integ.set_state(t0, x0, np.zeros(n), np.zeros(n))
        for i, cc in enumerate(self.s.contacts):  # forces and compressions of the start
            if cc.mode == 1:
                integ.c_force[i] = integ.c_p0[i]
                continue
            N, dofs, _ = contact_vector(self.s, i, t0)
            delta = ((x0[cc.wheel] if cc.wheel >= 0 else integ.c_p0[i])
                     - (N @ x0[dofs] if cc.rail else integ.c_p0[i]))
            integ.c_delta[i] = delta
            integ.c_force[i] = hertz_force(cc.contact.hertz_constant, delta)

    def labels(self) -> list[str]:
        """DOF labels in the subsystem's own order (for mapping states between systems)."""
        return list(self.s.labels)

    def do_step(self, t: float, H: float) -> StepReport:
        integ = self.integ
        now = integ.t
        if abs(now - t) > 1e-9 * max(H, 1e-300) + 1e-15:
            raise RuntimeError(f"{self.name}: asked to step from t = {t} s, state at {now} s")
        if now != self._t_applied:  # a second step on the same inputs: ramp on from here
            self._inputs_now(0.0, True)
        clock = integ.clock
        c0 = clock.tolist()  # newton iterations, rejected, accepted, above tolerance
        try:
            if self._quadratic:  # the chord over each micro-step
                n = max(int(np.ceil(H / integ.dt_max - 1e-9)), 1)
                for _ in range(n):
                    self._inputs_now(H / n, True)
                    integ.advance(H / n)
            else:
                integ.advance(H)
        except IntegrationError as exc:
            raise SubsystemDiverged(self.name, exc.time, exc.quantity) from exc
        self._calls += 1
        if self._calls % ENERGY_CHECK_EVERY == 0:
            ke = self.s.kinetic_energy(integ.v)
            if not ke <= self.s.energy_limit:
                raise SubsystemDiverged(self.name, integ.t, "kinetic energy [J]", ke)
        c1 = clock.tolist()
        return StepReport(c1[2] - c0[2], c1[0] - c0[0], c1[1] - c0[1], c1[3] - c0[3])

    def save_state(self) -> np.ndarray:
        return np.concatenate([self.integ.state(), [self._t_set], self._set.ravel()])

    def dynamic_slice(self) -> slice:
        return slice(1, 1 + 3 * self.s.n)  # after t in Newmark.state()

    def restore_state(self, state: np.ndarray) -> None:
        k = len(self.integ.state())
        self.integ.restore(state[:k])
        self._t_set = float(state[k])
        self._set.ravel()[:] = state[k + 1:]
        self._zero = [False, False]
        self._quadratic = bool(np.any(self._set[2]))
        self._inputs_now(0.0, True)

    def recording(self) -> Recording:
        return self._recording.declaration

    def record(self) -> dict[str, np.ndarray]:
        integ = self.integ
        return {k: np.array(v) for k, v in self._recording.series(
            integ.t, integ.stacked(self._recording.dofs), integ.c_force,
            integ.c_delta).items()}

    def snapshot(self) -> dict[str, np.ndarray]:
        return {k: np.array(v) for k, v in self._recording.snapshot(self.integ.x).items()}
