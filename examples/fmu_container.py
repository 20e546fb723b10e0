"""Couple the two FMUs of a split with FMPy's container FMU: a master railcosim did not write.

    railcosim fmu CASE --side upper -o upper.fmu
    railcosim fmu CASE --side lower -o lower.fmu
    python examples/fmu_container.py upper.fmu lower.fmu -H 1e-4 -o container.fmu
    python -c "import fmpy; print(fmpy.simulate_fmu('container.fmu', stop_time=0.01,
                                                      step_size=1e-4))"

Every input of one FMU is connected to the output of the same name of the other.  The
container (FMPy >= 0.3.2x, ``fmpy.container_fmu``) steps with a fixed step ``H``: at each step
it passes the connections in their order, then steps every FMU from the same time — a Jacobi
scheme.  The connections from outputs without feed-through (kinematics) come first, so a
feed-through output (an X-T side's force) is evaluated with the partner's new kinematics:
railcosim's ``cosim.scheme = "jacobi"`` with ``cosim.feedthrough = "exchange"``.

Only FMPy is imported (no railcosim): the same files load in any FMI 2.0 co-simulation master
(OMSimulator, MasterSim, libcosim, Simulink's FMU block), which needs the FMUs' Python
(with railcosim installed) at run time.
"""
from __future__ import annotations

import argparse
import tempfile
import uuid
from pathlib import Path

import attrs
from fmpy import read_model_description
from fmpy.container_fmu import Configuration
from fmpy.container_fmu.cli import create_container_fmu
from fmpy.container_fmu.config import Component, Connection
from fmpy.model_description import CoSimulation, ModelDescription, ModelVariable, Unknown


def container(fmus: dict[str, Path], out: Path, H: float,
              extra: tuple[tuple[str, str], ...] = ()) -> Path:
    """Write the container FMU of ``fmus`` (``name -> path``) stepping with ``H`` to ``out``;
    every connected output and the ``extra`` ``(fmu name, variable)`` are exposed as
    ``name.variable``."""
    comps = {n: Component(name=n, filename=Path(p).absolute(),
                          modelDescription=read_model_description(str(p)))
             for n, p in fmus.items()}
    variables = {n: {v.name: v for v in c.modelDescription.modelVariables}
                 for n, c in comps.items()}

    def float64(v):  # the container's configuration names FMI 3 types (FMPy 0.3.32 copies "Real")
        return attrs.evolve(v, type="Float64")

    links = []
    for src, comp in comps.items():
        feedthrough = {u.variable.name: u.dependencies is None or bool(u.dependencies)
                       for u in comp.modelDescription.outputs}
        for dst in comps:
            for name, v in variables[dst].items():
                if dst != src and v.causality == "input" and name in feedthrough:
                    links.append((feedthrough[name], src, dst, name))
    links.sort(key=lambda link: link[0])  # kinematics first, feed-through (forces) last
    connections = [Connection(comps[s], [float64(variables[s][n])], comps[d],
                              [float64(variables[d][n])]) for _, s, d, n in links]
    md = ModelDescription(fmiVersion="2.0", modelName="railcosim_container",
                          instantiationToken="{" + str(uuid.uuid4()) + "}",
                          variableNamingConvention="structured",
                          coSimulation=CoSimulation(modelIdentifier="container_fmu",
                                                    fixedInternalStepSize=H))
    # value reference 0 is the container's time: the mapped variables follow from 1
    md.modelVariables.append(ModelVariable(name="time", causality="independent",
                                           variability="continuous", type="Real",
                                           valueReference=0))
    mappings = {}
    for n, name in [(s, n) for _, s, _, n in links] + list(extra):
        v = ModelVariable(name=f"{n}.{name}", causality="output", variability="continuous",
                          type="Real", valueReference=len(md.modelVariables))
        md.modelVariables.append(v)
        md.outputs.append(Unknown(index=len(md.modelVariables), variable=v))
        md.initialUnknowns.append(Unknown(index=len(md.modelVariables), variable=v))
        mappings[v] = [(comps[n], variables[n][name])]
    config = Configuration(parallelDoStep=False, modelDescription=md,
                           components=list(comps.values()), connections=connections,
                           variableMappings=mappings)
    out = Path(out).absolute()
    with tempfile.TemporaryDirectory() as tmp:
        create_container_fmu(config, Path(tmp), out)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("upper", type=Path)
    p.add_argument("lower", type=Path)
    p.add_argument("-H", type=float, required=True, help="macro step [s]")
    p.add_argument("-o", "--out", type=Path, default=Path("container.fmu"))
    a = p.parse_args()
    if a.out.exists():
        p.error(f"{a.out} exists")
    print(container({"upper": a.upper, "lower": a.lower}, a.out, a.H))


if __name__ == "__main__":
    main()
