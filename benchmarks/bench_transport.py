"""Benchmark of the transport (railcosim.transport): latency, overhead, Jacobi concurrency.

1. Round trip of one W/R macro-step exchange (inputs with ``do_step``, the step report and the
   outputs back: one float each way) against a trivial side served in another process, over
   ipc and tcp loopback, with and without the server's ``busy`` heartbeat thread; next to the
   round trip of a bare pyzmq DEALER/ROUTER message (the machine's floor).
2. Overhead of worker processes (``cosim.processes``) against in-process: W/R X–T,
   Gauss–Seidel (and Jacobi), H = 1e-4 s, micro-step 1e-6 s; time of ``Master.step`` only.
3. The master's cost per macro step where the sides' own work is smallest: H = micro-step
   = 1e-6 s, in-process, W/R X–T Jacobi and R/S X–T Gauss–Seidel (wall and CPU time); and
   the wall time per macro step of the iterated coupling (Aitken, IQN-ILS) against the
   explicit schemes, W/R X–T at H = 1e-4 s.
4. ``--soil``: Jacobi on the sleeper/soil split (half-car, coarse medium soil) in-process and
   over two worker processes stepping concurrently (``start_step`` on both, then
   ``wait_step``; the soil worker on all cores but one, :func:`railcosim.runs.connect.worker_env`),
   against each side stepping alone in the same configuration.

Run:  python benchmarks/bench_transport.py [--quick] [--soil] [--master]  (--master: part 3 only)
"""
from __future__ import annotations

import os
import statistics
import subprocess
import sys
import time

import numpy as np

from timing import macro_step_times

N_EXCHANGE = 5000
WR = "paper/wheel_rigid_cosim_WR_XT_GS"


def _echo_server(address: str, heartbeat: float | None) -> None:
    """Serve a side doing nothing (in the child process)."""
    from railcosim.cosim.subsystem import StepReport, Subsystem
    from railcosim.transport.server import serve

    class Echo(Subsystem):
        name, inputs, outputs = "echo", {"contact.b.x": 1}, {"contact.force": 1}
        feedthrough, u = ("contact.force",), np.zeros(1)

        def initialize(self, t0, inputs):
            self.u = np.asarray(inputs["contact.b.x"], float)

        def set_inputs(self, values, rates=None):
            self.u = np.asarray(values["contact.b.x"], float)

        def do_step(self, t, H):
            return StepReport(micro_steps=1)

        def get_outputs(self):
            return {"contact.force": self.u * 2.0}

        def save_state(self):
            return self.u.copy()

        def restore_state(self, state):
            self.u = state.copy()

    serve(Echo(), address, side="lower", case_fields={}, heartbeat=heartbeat,
          ready=lambda a: print("ready", a, flush=True))


def _raw_server(address: str) -> None:
    import zmq
    sock = zmq.Context().socket(zmq.ROUTER)
    sock.bind(address)
    print("ready", address, flush=True)
    while True:
        frames = sock.recv_multipart()
        if frames[1] == b"quit":
            return
        sock.send_multipart(frames)


def _child(kind: str, address: str, heartbeat: str = "none") -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, __file__, "--child", kind, address, heartbeat],
                         stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().startswith("ready")
    return p


def _percentiles(samples: list[float]) -> str:
    s = sorted(samples)
    return (f"median {statistics.median(s) * 1e6:6.1f} µs, p10 {s[len(s) // 10] * 1e6:6.1f}, "
            f"p90 {s[9 * len(s) // 10] * 1e6:6.1f}")


def latency(n: int) -> None:
    import zmq

    from railcosim.transport.client import RemoteSubsystem
    for address in ("ipc:///tmp/railcosim-bench", "tcp://127.0.0.1:5591"):
        p = _child("raw", address)
        ctx = zmq.Context()
        sock = ctx.socket(zmq.DEALER)
        sock.connect(address)
        samples = []
        for i in range(n + 200):
            t0 = time.perf_counter()
            sock.send_multipart([b"x" * 40, b"y" * 8])
            sock.recv_multipart()
            if i >= 200:
                samples.append(time.perf_counter() - t0)
        sock.send_multipart([b"quit", b""])
        sock.close()
        ctx.term()
        p.wait()
        print(f"{address:28s} bare pyzmq round trip        {_percentiles(samples)}")
        for hb, shm in (("none", False), ("1.0", False), ("1.0", True)):
            if shm and not address.startswith("ipc"):
                continue
            p = _child("echo", address, hb)
            r = RemoteSubsystem(address, "lower", {}, timeout=10, shm=shm)
            r.initialize(0.0, {"contact.b.x": np.zeros(1)})
            u, t, H, samples = {"contact.b.x": np.ones(1)}, 0.0, 1e-4, []
            for i in range(n + 200):
                t0 = time.perf_counter()
                r.set_inputs(u)
                r.do_step(t, H)
                r.get_outputs()
                if i >= 200:
                    samples.append(time.perf_counter() - t0)
                t += H
            via = "shared memory" if r.channel is not None else "zmq"
            r.terminate()
            p.wait()
            print(f"{address:28s} W/R exchange, heartbeat {hb:4s} {via:13s} "
                  f"{_percentiles(samples)}")


def overhead(n_steps: int) -> None:
    from railcosim.cosim.master import Master
    from railcosim.io.case import load_case
    from railcosim.runs.connect import connect_sides
    from railcosim.runs.sides import integration_order
    for scheme in ("gauss_seidel", "jacobi"):
        times = {}
        for procs in (False, True):
            case = load_case(WR, [f"cosim.scheme='{scheme}'".replace("'", '"'),
                                  f"cosim.processes={'true' if procs else 'false'}"])
            upper, lower = connect_sides(case)
            m = Master(integration_order(case, upper, lower), scheme, case.cosim.feedthrough)
            m.initialize(0.0)
            H = case.cosim.macro_step
            times[procs] = min(macro_step_times(m, H, 20, 3, n_steps))
            for s in (upper, lower):
                s.terminate()
        print(f"W/R X-T {scheme:12s} H = 1e-4 s: in-process {times[False] * 1e6:7.1f} µs/macro "
              f"step, worker processes {times[True] * 1e6:7.1f} µs: ratio "
              f"{times[True] / times[False]:.3f} (best of 3 x {n_steps} steps)")


def master_cost(n_steps: int) -> None:
    from railcosim.cosim.master import Master
    from railcosim.io.case import load_case
    from railcosim.runs.sides import build_sides
    for split, scheme in (("wheel_rail", "jacobi"), ("rail_sleeper", "gauss_seidel")):
        case = load_case(None, ["solver.method='cosim'", f"cosim.split='{split}'",
                                "cosim.coupling='X-T'", f"cosim.scheme='{scheme}'",
                                "cosim.macro_step=1e-6"])
        m = Master(build_sides(case), scheme, case.cosim.feedthrough)
        m.initialize(0.0)
        for _ in range(1000):  # warm-up
            m.step(1e-6)
        wall, cpu = [], []
        for _ in range(5):
            t0, c0 = time.perf_counter(), time.thread_time()
            for _ in range(n_steps):
                m.step(1e-6)
            wall.append((time.perf_counter() - t0) / n_steps)
            cpu.append((time.thread_time() - c0) / n_steps)
        print(f"one macro step, {split} X-T {scheme}, H = dt = 1e-6 s: {min(wall) * 1e6:.1f} µs "
              f"wall, {min(cpu) * 1e6:.1f} µs CPU (best of 5 x {n_steps})")


def iteration_cost(n_steps: int) -> None:
    """Wall and CPU time per macro step of the iterated coupling (Aitken, IQN-ILS, at most 30
    passes to the default tolerance) against the explicit scheme: W/R X-T, H = 1e-4 s
    (micro-step 1e-6 s), Jacobi ``held`` (the 28 % error case of issue 10) and Gauss-Seidel;
    best of 3 x ``n_steps`` after 20 steps, the mean passes per macro step."""
    from railcosim.errors import CoSimulationDiverged
    from railcosim.io.case import load_case
    from railcosim.runs.cosim import make_master
    from railcosim.runs.sides import build_sides
    H = 1e-4
    for scheme, ft in (("jacobi", "held"), ("gauss_seidel", "exchange")):
        for acc in ("explicit", "aitken", "iqn-ils"):
            sets = ["solver.method='cosim'", "cosim.split='wheel_rail'", "cosim.coupling='X-T'",
                    f"cosim.scheme='{scheme}'", f"cosim.feedthrough='{ft}'",
                    f"cosim.macro_step={H}"]
            if acc != "explicit":
                sets += ["cosim.iterations.max=30", f"cosim.iterations.acceleration='{acc}'"]
            case = load_case(None, sets)
            m = make_master(case, build_sides(case))
            m.initialize(0.0)
            wall, cpu, passes = [], [], []
            try:
                for _ in range(20):
                    m.step(H)
                for _ in range(3):
                    t0, c0 = time.perf_counter(), time.thread_time()
                    passes += [m.step(H).iterations for _ in range(n_steps)]
                    wall.append((time.perf_counter() - t0) / n_steps)
                    cpu.append((time.thread_time() - c0) / n_steps)
            except CoSimulationDiverged as exc:
                print(f"W/R X-T {scheme:12s} {ft:8s} {acc:8s} H = 1e-4 s: {exc}")
                continue
            print(f"W/R X-T {scheme:12s} {ft:8s} {acc:8s} H = 1e-4 s: {min(wall) * 1e6:7.1f} µs "
                  f"wall, {min(cpu) * 1e6:7.1f} µs CPU per macro step, "
                  f"{np.mean(passes):.2f} passes (best of 3 x {n_steps})")


def _alone(sides, t: float, H: float, n_steps: int) -> dict[str, float]:
    """Seconds per step of each side stepping alone (its inputs held), best of 2."""
    out = {}
    for s in sides:
        best = []
        for r in range(2):
            t0 = time.perf_counter()
            for k in range(n_steps):
                s.do_step(t + (r * n_steps + k) * H, H)
            best.append((time.perf_counter() - t0) / n_steps)
        out[s.name] = min(best)
    return out


def jacobi_soil(n_steps: int) -> None:
    """Jacobi on the soil split, in-process (sequential) and in two worker processes
    (concurrent); each side alone measured in the same configuration (after the Jacobi steps,
    from where they ended)."""
    from railcosim.cosim.master import Master
    from railcosim.io.case import load_case
    from railcosim.runs.connect import connect_sides
    from railcosim.runs.sides import start_guess
    over = ["foundation.target_frequency=15", "cosim.scheme='jacobi'".replace("'", '"')]
    for procs in (False, True):
        case = load_case("paper/halfcar_medium_J", over + [f"cosim.processes={str(procs).lower()}"])
        H = case.cosim.macro_step
        upper, lower = connect_sides(case)
        m = Master([upper, lower], "jacobi", case.cosim.feedthrough)
        m.initialize(0.0, start_guess(case))
        wall = min(macro_step_times(m, H, 3, 2, n_steps))
        alone = _alone([upper, lower], m.t, H, max(n_steps // 2, 1))
        where = "two worker processes" if procs else "in-process (sequential)"
        print(f"soil split, {lower.recording().attrs['soil_dofs']} soil DOFs, H = {H:g} s, "
              f"{where}: Jacobi {wall * 1e3:.2f} ms per macro step; alone "
              + ", ".join(f"{k} {v * 1e3:.2f} ms" for k, v in alone.items())
              + f": {wall / max(alone.values()):.2f} x the slower side, "
              f"{wall / sum(alone.values()):.2f} x both in sequence (best of 2 x {n_steps})")
        for s in (upper, lower):
            s.terminate()


def main() -> None:
    if sys.argv[1:2] == ["--child"]:
        kind, address, hb = sys.argv[2:5]
        if kind == "raw":
            _raw_server(address)
        else:
            _echo_server(address, None if hb == "none" else float(hb))
        return
    quick = "--quick" in sys.argv
    print(f"{os.uname().nodename}, {os.cpu_count()} cores; load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    if "--master" not in sys.argv:
        latency(500 if quick else N_EXCHANGE)
        overhead(100 if quick else 500)
    master_cost(2000 if quick else 20000)
    iteration_cost(50 if quick else 300)
    if "--soil" in sys.argv:
        jacobi_soil(5 if quick else 20)
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
