"""An FMI 2.0 co-simulation FMU as a railcosim :class:`Subsystem` (FMPy).

:func:`open_fmu` checks a file before anything runs (exists, is an FMU, FMI 2.0, co-simulation,
a binary for this platform) and :func:`coupling_map` checks a variable map against its
variables; both raise :class:`FmuInvalid` with one line naming the FMU and the variable.
During a run a failed FMI call raises :class:`FmuCallFailed` (a
:class:`~railcosim.errors.SubsystemDiverged`: the run stops with its partial result) naming the
FMU, the call and the FMU's last log message.

The map ``{fmu_variable: coupling_variable}`` takes scalars (``"F": "contact.force[1]"``,
1-based) or whole arrays (``"contact_force": "contact.force"`` for ``contact_force[1..n]``).
State handling (``save_state``/``restore_state``) needs ``canGetAndSetFMUstate`` and
``canSerializeFMUstate``; :meth:`FmuSubsystem.check_state` tries one save, step and restore
before it is relied on.  Input rates need ``canInterpolateInputs`` (first derivatives).
"""
from __future__ import annotations

import json
import re
import shutil
import zipfile
from ctypes import byref
from pathlib import Path
from xml.etree import ElementTree

import numpy as np

from ..cosim.subsystem import Recording, StepReport, Subsystem
from ..errors import SubsystemDiverged
from .fmu_export import RECORDED_PREFIX, RECORDING, REPORT, fmi_names, recorded_sizes
from .protocol import decode_recording

INDEXED = re.compile(r"^(.*)\[(\d+)\]$")


class FmuInvalid(ValueError):
    """An FMU or a variable map that cannot be used (one line)."""


class FmuCallFailed(SubsystemDiverged):
    """An FMI call that returned an error status during the run."""


def open_fmu(path: str | Path):
    """The model description of the FMI 2.0 co-simulation FMU ``path`` (checked)."""
    from fmpy import platform, read_model_description, supported_platforms

    path = Path(path)
    if not path.is_file():
        raise FmuInvalid(f"{path}: no such FMU file")
    if not zipfile.is_zipfile(path):
        raise FmuInvalid(f"{path}: not an FMU (no zip archive)")
    try:
        with zipfile.ZipFile(path) as z:
            version = ElementTree.fromstring(z.read("modelDescription.xml")).get("fmiVersion")
        if version != "2.0":
            raise FmuInvalid(f"{path}: FMI version {version}; railcosim couples FMI 2.0 FMUs")
        md = read_model_description(str(path), validate=False)
    except FmuInvalid:
        raise
    except Exception as exc:  # zipfile, XML and FMPy raise many kinds for a broken FMU
        raise FmuInvalid(f"{path}: unreadable FMU or modelDescription.xml "
                         f"({type(exc).__name__}: {str(exc).splitlines()[0]})") from None
    if md.coSimulation is None:
        raise FmuInvalid(f"{path}: model exchange only; railcosim couples co-simulation FMUs")
    try:
        platforms = supported_platforms(str(path))
    except Exception as exc:
        raise FmuInvalid(f"{path}: unreadable archive ({exc})") from None
    if platform not in platforms:
        raise FmuInvalid(f"{path}: no binary for this platform ({platform}); it has "
                         f"{', '.join(p for p in platforms if p != 'c-code') or 'none'}")
    return md


def _expand(md, path, var_map: dict[str, str]) -> dict[str, tuple[str, int]]:
    """``{fmu scalar variable: (coupling variable, 0-based index)}`` from the map."""
    names = {v.name for v in md.modelVariables}
    out = {}
    for fmu_name, coupling in var_map.items():
        m = INDEXED.match(coupling)
        if fmu_name in names:
            out[fmu_name] = (m.group(1), int(m.group(2)) - 1) if m else (coupling, 0)
            continue
        n = 0
        while f"{fmu_name}[{n + 1}]" in names:
            n += 1
        if n == 0 or m:
            io = sorted(v.name for v in md.modelVariables if v.causality in ("input", "output"))
            raise FmuInvalid(f"{path}: no variable '{fmu_name}'"
                             f"{'' if n == 0 else ' to map to the entry ' + coupling} (inputs "
                             f"and outputs: {', '.join(io[:12])}{' ...' if len(io) > 12 else ''})")
        out.update({f"{fmu_name}[{i + 1}]": (coupling, i) for i in range(n)})
    return out


def coupling_map(md, path, var_map: dict[str, str]):
    """Inputs and outputs of the FMU as coupling arrays: two ``{coupling: [value refs]}``."""
    by_name = {v.name: v for v in md.modelVariables}
    found: dict[str, dict[str, dict[int, int]]] = {"input": {}, "output": {}}
    for fmu_name, (coupling, i) in _expand(md, path, var_map).items():
        v = by_name[fmu_name]
        if v.causality not in found or v.type != "Real":
            raise FmuInvalid(f"{path}: variable '{fmu_name}' is a {v.type} {v.causality}; the "
                             "map takes Real inputs and outputs")
        entries = found[v.causality].setdefault(coupling, {})
        if i in entries:
            raise FmuInvalid(f"{path}: '{coupling}[{i + 1}]' mapped twice")
        entries[i] = v.valueReference
    arrays = []
    for causality, groups in found.items():
        refs = {}
        for coupling, entries in groups.items():
            if sorted(entries) != list(range(len(entries))):
                missing = sorted(set(range(max(entries) + 1)) - set(entries))
                raise FmuInvalid(f"{path}: no FMU {causality} mapped to '{coupling}"
                                 f"[{missing[0] + 1}]'")
            refs[coupling] = [entries[i] for i in range(len(entries))]
        arrays.append(refs)
    return arrays[0], arrays[1]


def _recording(path: Path) -> dict | None:
    """The recording a railcosim FMU declares (``resources/railcosim_recording.json``)."""
    with zipfile.ZipFile(path) as z:
        try:
            return json.loads(z.read(f"resources/{RECORDING}"))
        except KeyError:
            return None


class FmuSubsystem(Subsystem):
    """The FMU ``path`` coupled through ``var_map`` (see the module docstring).

    ``probe_step``: the step :meth:`check_state` tries (the macro step).
    """

    def __init__(self, path: str | Path, name: str, var_map: dict[str, str],
                 probe_step: float = 1e-4):
        from fmpy import calloc, extract, free
        from fmpy.fmi2 import (
            FMU2Slave,
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )
        from fmpy.logging import addLoggerProxy

        self.path = path = Path(path)
        self.name, self.probe_step = name, probe_step
        md = self.md = open_fmu(path)
        self._in, self._out = coupling_map(md, path, var_map)
        self.inputs = {k: len(v) for k, v in self._in.items()}
        self.outputs = {k: len(v) for k, v in self._out.items()}
        by_ref = {v.valueReference: v for v in md.modelVariables}
        deps = {u.variable.valueReference: u.dependencies for u in md.outputs}
        self.feedthrough = tuple(k for k, refs in self._out.items()
                                 if any(deps.get(r) is None or deps.get(r) for r in refs))
        cs = md.coSimulation
        self.can_state = bool(cs.canGetAndSetFMUstate and cs.canSerializeFMUstate)
        self.can_rates = bool(cs.canInterpolateInputs)
        self.variable_step = bool(cs.canHandleVariableCommunicationStepSize)
        refs = {v.name: v.valueReference for v in by_ref.values()}
        self._declare(_recording(path), refs)
        # a railcosim FMU reports its micro-steps and iterations (others: zeros)
        self._report = [refs[n] for n in REPORT] if all(n in refs for n in REPORT) else None
        self._log: list[str] = []
        self._callbacks = cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(self._logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(cb))
        self._dir = extract(str(path))
        self.t, self._mode, self._state_checked, self._H = 0.0, "new", False, None
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=self._dir, instanceName=name,
                             modelIdentifier=cs.modelIdentifier)
        self._call("fmi2Instantiate", self.fmu.instantiate, callbacks=cb, loggingOn=True)

    def _logger(self, env, instance, status, category, message) -> None:
        if status >= 2:  # discard, error, fatal
            self._log.append(message.decode("utf-8", "replace").strip())

    def _call(self, what: str, fn, *args, **kwargs):
        """``fn(*args, **kwargs)``; a failure is :class:`FmuCallFailed` naming ``what`` (an FMI
        call; ``{}`` fields are filled with ``args`` only then: no formatting per call)."""
        try:
            return fn(*args, **kwargs)
        except Exception as exc:
            what = what.format(*args, **kwargs)
            last = f"; FMU log: {self._log[-1].splitlines()[-1]}" if self._log else ""
            raise FmuCallFailed(self.name, self.t,
                                f"{self.path.name}: {what} failed ({exc}){last}") from None

    def _declare(self, rec: dict | None, refs: dict[str, int]) -> None:
        """The series and snapshots a railcosim FMU records, read back as outputs."""
        self._series: dict[str, list[int]] = {}
        self._snaps: dict[str, list[int]] = {}
        if rec is None:
            self._recording = Recording()
            return
        self._recording = decode_recording(rec)
        sizes = recorded_sizes(self._recording)
        for store, kind, size in ((self._series, "series", sizes[0]),
                                  (self._snaps, "snap", sizes[1])):
            for k, n in size.items():
                store[k] = [refs[label] for label in fmi_names(k, n, RECORDED_PREFIX[kind])]

    # -- the contract ----------------------------------------------------------------------
    def _set(self, values: dict[str, np.ndarray]) -> None:
        for k, refs in self._in.items():
            v = np.asarray(values[k], float)
            if v.shape != (len(refs),):
                raise ValueError(f"{self.name}: input {k} has shape {v.shape}, "
                                 f"expected ({len(refs)},)")
            self._call("fmi2SetReal(" + k + ")", self.fmu.setReal, refs, v.tolist())

    def initialize(self, t0: float, inputs) -> None:
        if self._mode != "init":
            if self._mode != "new":
                self._call("fmi2Reset", self.fmu.reset)
            self.t = float(t0)
            self._call("fmi2SetupExperiment", self.fmu.setupExperiment, startTime=self.t)
            self._call("fmi2EnterInitializationMode", self.fmu.enterInitializationMode)
            self._mode = "init"
        self._set(inputs)

    def _running(self) -> None:
        if self._mode == "init":
            self._call("fmi2ExitInitializationMode", self.fmu.exitInitializationMode)
            self._mode = "step"
        elif self._mode != "step":
            raise RuntimeError(f"{self.name}: not initialized")

    def set_inputs(self, values, rates=None) -> None:
        self._set(values)
        if rates is not None and any(np.any(np.asarray(r) != 0) for r in rates.values()):
            if not self.can_rates:
                raise ValueError(f"{self.name}: {self.path.name} cannot interpolate inputs "
                                 "(canInterpolateInputs = false): no input rates")
            for k, refs in self._in.items():
                self._call("fmi2SetRealInputDerivatives(" + k + ")",
                           self.fmu.setRealInputDerivatives,
                           refs, [1] * len(refs), np.asarray(rates[k], float).tolist())

    def do_step(self, t: float, H: float) -> StepReport:
        self._running()
        if abs(self.t - t) > 1e-9 * max(H, 1e-300) + 1e-15:
            raise RuntimeError(f"{self.name}: asked to step from t = {t} s, state at {self.t} s")
        self._H = H if self._H is None else self._H
        if H != self._H and not self.variable_step:
            raise FmuCallFailed(self.name, t, f"{self.path.name}: cannot change its step from "
                                f"{self._H:g} s to {H:g} s (canHandleVariableCommunicationStepSize"
                                " = false)")
        self._call("fmi2DoStep(t = {currentCommunicationPoint:.9g} s, "
                   "H = {communicationStepSize:.6g} s)", self.fmu.doStep,
                   currentCommunicationPoint=t, communicationStepSize=H)
        self.t = t + H
        if self._report is None:
            return StepReport()
        return StepReport(*(int(v) for v in self._call("fmi2GetReal(report)",
                                                        self.fmu.getReal, self._report)))

    def _get(self, refs: dict[str, list[int]]) -> dict[str, np.ndarray]:
        return {k: np.array(self._call("fmi2GetReal(" + k + ")", self.fmu.getReal, r), float)
                for k, r in refs.items()}

    def get_outputs(self) -> dict[str, np.ndarray]:
        return self._get(self._out)

    def check_state(self) -> None:
        """One save, step, restore and the same step again: both steps end alike and the
        restored outputs are those of the save (else :class:`FmuCallFailed`)."""
        if self._state_checked:
            return
        if not self.can_state:
            raise FmuCallFailed(self.name, self.t, f"{self.path.name}: cannot get, set and "
                                "serialize its state (canGetAndSetFMUstate, canSerializeFMUstate)")
        saved, before, ends = self._save(), self.get_outputs(), []
        for _ in range(2):
            self.do_step(self.t, self.probe_step)
            ends.append(self.get_outputs())
            self._restore(saved)
        again = self.get_outputs()
        for k in before:
            if not (np.array_equal(ends[0][k], ends[1][k]) and np.array_equal(before[k], again[k])):
                raise FmuCallFailed(self.name, self.t, f"{self.path.name}: its state does not "
                                    f"restore (output '{k}' after fmi2SetFMUstate differs)")
        self._state_checked = True

    def _save(self) -> np.ndarray:
        self._running()
        state = self._call("fmi2GetFMUstate", self.fmu.getFMUstate)
        try:
            raw = self._call("fmi2SerializeFMUstate", self.fmu.serializeFMUstate, state)
        finally:
            self._call("fmi2FreeFMUstate", self.fmu.freeFMUstate, state)
        return np.concatenate([[self.t], np.frombuffer(raw, np.uint8).astype(float)])

    def _restore(self, state: np.ndarray) -> None:
        self._running()
        raw = np.asarray(state[1:]).astype(np.uint8).tobytes()
        handle = self._call("fmi2DeSerializeFMUstate", self.fmu.deSerializeFMUstate, raw)
        try:
            self._call("fmi2SetFMUstate", self.fmu.setFMUstate, handle)
        finally:
            self._call("fmi2FreeFMUstate", self.fmu.freeFMUstate, handle)
        self.t = float(state[0])

    def save_state(self) -> np.ndarray:
        """``[t, serialized FMU state bytes...]`` (one float per byte), after
        :meth:`check_state`."""
        self.check_state()
        return self._save()

    def restore_state(self, state: np.ndarray) -> None:
        self.check_state()
        self._restore(state)

    def recording(self) -> Recording:
        return self._recording

    def record(self) -> dict[str, np.ndarray]:
        return self._get(self._series) if self._series else {}

    def snapshot(self) -> dict[str, np.ndarray]:
        return self._get(self._snaps) if self._snaps else {}

    def terminate(self) -> None:
        if self._mode == "done":
            return
        if self._mode in ("init", "step"):
            try:
                self.fmu.terminate()
            except Exception:  # an FMU that failed may refuse; it is freed all the same
                pass
        self.fmu.freeInstance()
        self._mode = "done"
        shutil.rmtree(self._dir, ignore_errors=True)

