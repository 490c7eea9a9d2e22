"""Cost of one plant-FMU communication step under fmpy (issue target: <= 100 us).

One step = set the 20 heater commands, doStep, read the 20 zone temperatures
and the 20 heater-power feedbacks (what the controller consumes). Measured
two ways: through fmpy's convenience API (``setBoolean``/``doStep``/``getReal``,
which rebuild ctypes arrays on each call) and through fmpy's FMI functions with
preallocated buffers (``orchestration.cosim.fmi.Port``, what the master uses).

    python benchmarks/bench_plant_step.py [--steps 20000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from orchestration.cosim.fmi import FmuInstance
from orchestration.interop.fmus import ensure_built

ZONES = range(1, 21)


def bench_convenience(path, steps: int) -> float:
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    cmd = [vr[f"heater_cmd_{z}"] for z in ZONES]
    out = [vr[f"T_zone_{z}"] for z in ZONES] + [vr[f"P_heater_{z}"] for z in ZONES]
    pattern = [[(k + z) % 5 == 0 for z in ZONES] for k in range(7)]
    t0 = time.perf_counter()
    for k in range(steps):
        fmu.setBoolean(cmd, pattern[k % 7])
        fmu.doStep(currentCommunicationPoint=60.0 * k, communicationStepSize=60.0)
        fmu.getReal(out)
    elapsed = time.perf_counter() - t0
    fmu.terminate()
    fmu.freeInstance()
    return elapsed / steps


def bench_ports(path, steps: int) -> float:
    with FmuInstance(path, "bench") as inst:
        inst.initialize()
        cmd = inst.port([f"heater_cmd_{z}" for z in ZONES], "Boolean")
        out = inst.port([f"T_zone_{z}" for z in ZONES] + [f"P_heater_{z}" for z in ZONES])
        pattern = np.array([[(k + z) % 5 == 0 for z in ZONES] for k in range(7)], dtype=np.int32)
        t0 = time.perf_counter()
        for k in range(steps):
            cmd.push(pattern[k % 7])
            inst.do_step(60.0 * k, 60.0)
            out.pull()
        return (time.perf_counter() - t0) / steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    path = ensure_built(["plant"])["plant"]
    for label, fn in (("fmpy convenience API", bench_convenience),
                      ("fmpy FMI calls, preallocated buffers", bench_ports)):
        runs = [fn(path, args.steps) * 1e6 for _ in range(args.repeats)]
        print(f"{label:40s} best {min(runs):6.1f} us/step, median {np.median(runs):6.1f} "
              f"({args.repeats} x {args.steps} steps)")


if __name__ == "__main__":
    main()
