"""A railcosim subsystem as an FMI 2.0 co-simulation FMU (pythonfmu; FMI 3.0: :mod:`.fmu_export3`).

The FMU holds, as resources, a small slave module and ``railcosim_side.json`` (the case as JSON
and the side's name); when instantiated it rebuilds the side from the case
(``runs.sides.build_side``) and runs it in the host's Python, which must have railcosim (and
its dependencies) installed: pythonfmu's binary embeds no interpreter of its own.

Variables (FMI structured names, 1-based indices): every coupling array ``g.a.x`` of ``n``
entries is ``g_a_x[1]`` .. ``g_a_x[n]`` (inputs: causality ``input``; outputs: ``output``),
followed by the side's recorded series and snapshots as further outputs
(``record.contact_force[1]``, ``snapshot.rail_deflection[40]``; their declaration in
``railcosim_recording.json``) and the last step's report (``report.micro_steps``, ...).
``ModelStructure``
lists the direct feed-through: a force output depends on every input, the other outputs on none.

The inputs start at the coupling values of the case's static start (``railcosim fmu``), so a
side alone starts in equilibrium.
Initialization mode: reading outputs gives the static equilibrium under the inputs set so far
(``Subsystem.initialize``); inputs set after the last read (or before exit, if none) are held
from the start time.  Capabilities: ``canGetAndSetFMUstate`` and ``canSerializeFMUstate`` from
``save_state``/``restore_state`` (JSON of the float state, exact); variable communication step
size; no input derivatives (pythonfmu 0.7 does not implement ``fmi2SetRealInputDerivatives``).
"""
from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import astuple, fields
from pathlib import Path

import numpy as np
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status

from ..cosim.subsystem import Recording, StepReport, Subsystem
from ..errors import SubsystemDiverged
from .protocol import encode_recording

SPEC = "railcosim_side.json"
RECORDING = "railcosim_recording.json"
RECORDED_PREFIX = {"series": "record.", "snap": "snapshot."}  # beside the coupling names
REPORT = tuple(f"report.{f.name}" for f in fields(StepReport))  # the last step's counts
SLAVE_MODULE = '''"""railcosim: one side of a case's split (railcosim_side.json) as an FMU slave."""
{imports}


class RailcosimSide({bases}):
    def build_subsystem(self, spec):
        from railcosim.io.case import case_from_dict
        from railcosim.runs.sides import build_side
        return build_side(case_from_dict(spec["case"]), spec["side"])
'''
FLAVOURS = {  # FMI version: (library, imports, bases, module file, capability options)
    # pythonfmu's loader takes the module's one slave class; pythonfmu3 finds it by a regular
    # expression on the text: its bases must name Fmi3Slave
    2: ("pythonfmu", "from railcosim.transport import fmu_export", "fmu_export.SubsystemSlave",
        "railcosim_side", {"canGetAndSetFMUstate": True, "canSerializeFMUstate": True}),
    3: ("pythonfmu3", "from pythonfmu3 import Fmi3Slave\nfrom railcosim.transport import "
        "fmu_export3", "fmu_export3.SubsystemSlave3, Fmi3Slave", "railcosim_side3",
        {"canGetAndSetFMUState": True, "canSerializeFMUState": True}),
}


def fmi_names(name: str, n: int, prefix: str = "") -> list[str]:
    """FMI structured names of the ``n`` entries of array ``name``: ``a.b.c`` -> ``a_b_c[1..n]``
    (after ``prefix``)."""
    base = prefix + name.replace(".", "_")
    return [f"{base}[{i}]" for i in range(1, n + 1)]


def recorded_sizes(rec: Recording) -> tuple[dict[str, int], dict[str, int]]:
    """Flat sizes of the series and snapshots of ``rec`` whose dimensions it declares."""
    dims = {c.name: len(c.values) for c in rec.coordinates}

    def sizes(variables):
        return {v.name: int(np.prod([dims[d] for d in v.dims]))
                for v in variables if all(d in dims for d in v.dims)}
    return sizes(rec.series), sizes(rec.snapshots)


class SideSlave:
    """The FMI slave logic around the :class:`Subsystem` of :meth:`build_subsystem`, for
    pythonfmu's FMI 2.0 (:class:`SubsystemSlave`) and pythonfmu3's FMI 3.0 slaves.

    Value references: the inputs, the coupling outputs, the series, the snapshots, each a
    contiguous block in the order of the subsystem's declarations.
    """

    description = "railcosim co-simulation subsystem"

    def build_subsystem(self, spec: dict) -> Subsystem:  # pragma: no cover - in the module
        raise NotImplementedError

    # the FMI flavour's variable class and enumerations (pythonfmu's or pythonfmu3's)
    _real, _causality, _variability = Real, Fmi2Causality, Fmi2Variability

    def _register(self, label: str, index: int, kind: str, feedthrough: bool) -> None:
        causality = self._causality.input if kind == "in" else self._causality.output
        var = self._real(label, causality=causality, variability=self._variability.continuous,
                         getter=lambda: self._v[index],
                         setter=(lambda v: self._set(index, v)) if kind == "in" else None)
        var.feedthrough = feedthrough
        self.register_variable(var, nested=False)

    def _setup(self) -> None:
        spec = json.loads((Path(self.resources) / SPEC).read_text())
        self.modelName = spec["model_name"]
        self.sub = sub = self.build_subsystem(spec)
        series, snaps = recorded_sizes(sub.recording())
        self._blocks: dict[str, dict[str, slice]] = {}
        pos = 0
        for kind, arrays in (("in", sub.inputs), ("out", sub.outputs), ("series", series),
                             ("snap", snaps), ("report", {"report": len(REPORT)})):
            self._blocks[kind] = {}
            for name, n in arrays.items():
                self._blocks[kind][name] = slice(pos, pos + n)
                pos += n
        self._v = np.zeros(pos)
        for k, s in self._blocks["in"].items():
            self._v[s] = spec["start"][k]
        self._n_in = sum(sub.inputs.values())
        self._fresh: set[str] = set()
        self._t0, self._mode, self._dirty, self._initialized = 0.0, "init", False, False
        self._reading = False
        deps = sub.feedthrough
        for kind, arrays in self._blocks.items():
            for name, block in arrays.items():
                names = REPORT if kind == "report" else fmi_names(
                    name, block.stop - block.start, RECORDED_PREFIX.get(kind, ""))
                for i, label in enumerate(names):
                    self._register(label, block.start + i, kind, name in deps)

    # -- FMI calls -------------------------------------------------------------------------
    def setup_experiment(self, start_time, *args, **kwargs):
        self._t0 = float(start_time)

    def exit_initialization_mode(self):
        self._sync()
        self._mode = "step"

    def _set(self, index: int, value: float) -> None:
        if index >= self._n_in:
            raise ValueError(f"{self.modelName}: value reference {index} is no input")
        self._v[index] = value
        self._dirty = True
        self._fresh.clear()

    def _set_values(self, vrs, values):
        for vr, value in zip(vrs, values, strict=True):
            self._set(int(vr), float(value))

    def _sync(self) -> None:
        """Hand the inputs set since the last call to the subsystem (initialization mode: its
        static equilibrium under them, the first time or while outputs are read)."""
        if not (self._dirty or not self._initialized):
            return
        inputs = {k: self._v[s].copy() for k, s in self._blocks["in"].items()}
        if self._mode == "init" and (not self._initialized or self._reading):
            self.sub.initialize(self._t0, inputs)
            self._initialized = True
        else:
            self.sub.set_inputs(inputs)
        self._dirty = False

    def _get_values(self, vrs):
        self._reading = True
        try:
            self._sync()
        finally:
            self._reading = False
        kinds = {kind for vr in vrs for kind, arrays in self._blocks.items()
                 for s in arrays.values() if s.start <= vr < s.stop}
        for kind, values in (("out", self.sub.get_outputs), ("series", self.sub.record),
                             ("snap", self.sub.snapshot)):
            if kind in kinds and kind not in self._fresh:
                got = values()
                for name, s in self._blocks[kind].items():
                    self._v[s] = np.ravel(got[name])
                self._fresh.add(kind)
        return [float(self._v[vr]) for vr in vrs]

    def _step(self, current_time, step_size, error_status) -> bool:
        self._sync()
        self._fresh.clear()
        try:
            report = self.sub.do_step(float(current_time), float(step_size))
        except SubsystemDiverged as exc:
            self.log(str(exc), error_status)
            return False
        self._v[self._blocks["report"]["report"]] = astuple(report)
        return True

    def terminate(self):
        self.sub.terminate()

    def _get_fmu_state(self):
        self._sync()
        return {"sub": np.asarray(self.sub.save_state(), float).tolist(),
                "inputs": self._v[:self._n_in].tolist(), "mode": self._mode}

    def _set_fmu_state(self, state):
        self.sub.restore_state(np.array(state["sub"], float))
        self._v[:self._n_in] = state["inputs"]
        self._mode, self._dirty, self._initialized = state["mode"], False, True
        self._fresh.clear()


class SubsystemSlave(SideSlave, Fmi2Slave):
    """FMI 2.0 co-simulation slave (pythonfmu) of a railcosim subsystem."""

    def __init__(self, **kwargs):
        Fmi2Slave.__init__(self, **kwargs)
        self._setup()

    def set_real(self, vrs, values):
        self._set_values(vrs, values)

    def get_real(self, vrs):
        return self._get_values(vrs)

    def do_step(self, current_time, step_size):
        return self._step(current_time, step_size, Fmi2Status.error)

    # -- model description ---------------------------------------------------------------------
    def to_xml(self, model_options=dict()):  # noqa: B006 - pythonfmu's signature
        """pythonfmu's description with the feed-through in ``ModelStructure`` (``Outputs`` and
        the ``InitialUnknowns`` FMI requires for calculated outputs)."""
        root = super().to_xml(model_options)
        structure = root.find("ModelStructure")
        inputs = " ".join(str(vr + 1) for vr, v in self.vars.items()
                          if v.causality == Fmi2Causality.input)
        outputs = structure.find("Outputs")
        if outputs is None:
            return root
        initial = type(structure)("InitialUnknowns")
        for unknown in outputs:
            var = self.vars[int(unknown.get("index")) - 1]
            unknown.set("dependencies", inputs if var.feedthrough else "")
            initial.append(type(structure)("Unknown", dict(unknown.attrib)))
        structure.append(initial)
        return root


def export_fmu(case_json: dict, side: str, sub: Subsystem, out: str | Path,
               overwrite: bool = False, start: dict[str, np.ndarray] | None = None,
               fmi: int = 2) -> Path:
    """Write the FMI ``fmi`` (2 or 3) FMU of ``side`` of the case ``case_json``
    (``Case.model_dump(mode="json")`` with no FMU sides) to ``out``, atomically; ``sub`` is
    that side built here (for the recording's declaration); ``start``: the inputs' start
    values (default zeros)."""
    import importlib

    library, imports, bases, script_name, state = FLAVOURS[fmi]
    FmuBuilder = importlib.import_module(f"{library}.builder").FmuBuilder

    out = Path(out)
    if out.exists() and not overwrite:
        raise FileExistsError(f"{out} exists (--overwrite to replace it)")
    with tempfile.TemporaryDirectory(prefix="railcosim_fmu_") as tmp:
        tmp = Path(tmp)
        script = tmp / f"{script_name}.py"
        script.write_text(SLAVE_MODULE.format(imports=imports, bases=bases))
        spec, rec = tmp / SPEC, tmp / RECORDING
        start_inputs = {k: np.asarray((start or {}).get(k, np.zeros(n)), float).tolist()
                        for k, n in sub.inputs.items()}
        spec.write_text(json.dumps({"case": case_json, "side": side, "start": start_inputs,
                                    "model_name": f"railcosim_{side}"}))
        rec.write_text(json.dumps(encode_recording(sub.recording())))
        built = FmuBuilder.build_FMU(script, dest=tmp / "build", project_files=[spec, rec],
                                     **state, needsExecutionTool=True,
                                     canHandleVariableCommunicationStepSize=True)
        part = out.parent / f".{out.name}.{os.getpid()}.part"
        try:
            shutil.copyfile(built, part)
            os.replace(part, out)
        finally:
            part.unlink(missing_ok=True)
    return out
