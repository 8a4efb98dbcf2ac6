"""Benchmark of the plant FMU's step (1 ms with its RK4 substeps): from C, from fmpy, through PlantFMU.

The C replay runs three times in the same session: the FMU as built (one call of the generated
``<robot>_rk4`` per substep), and its library rebuilt from the FMU's sources with
``-DPLANT_PER_STAGE`` (each RK4 stage its own calls of the generated dynamics and contact, the
substep before the fused one) at the scenario's substep and at the former default of 1e-4 s, so
both savings are measured ratios (and the fused and per-stage runs must end in the same state). All
three replay the commanded torques of a recorded ``paper`` run (so the plant goes through free
motion, the collision and the contact phase) on the FMI 3.0 FMU with the scenario's parameters. Per step: set ``tau``,
``doStep``, get the Float64 outputs the master logs. The C harness (``cosim/bench/c/fmu_bench.c``)
loads the FMU's binary with dlopen and calls its FMI functions directly.
"""

from __future__ import annotations

import json
import time
import zipfile
from pathlib import Path

import numpy as np
from fmpy import read_model_description

from codegen.build import WARNINGS, compile_shared

from ..master import _bind, default_plant, required_inputs
from ..plant.build import FMI_HEADERS
from ..plant.fmu import PlantFMU
from ..plant.generate import DEFINITIONS, source_set
from .timing import median, run_tool

__all__ = ["bench_plant"]

HERE = Path(__file__).resolve().parent
#: The substep of every bundled scenario before it was chosen by accuracy (cosim.bench.substep), s.
FORMER_SUBSTEP = 1e-4


def _harness(work: Path) -> Path:
    exe = work / "fmu_bench"
    run_tool(["cc", *WARNINGS, "-O2", HERE / "c" / "fmu_bench.c", "-o", exe, "-ldl"])
    return exe


def _per_stage_binary(unzip: Path, robot: str, ident: str) -> Path:
    """The FMU's FMI 3.0 library rebuilt from its own ``sources/`` with ``-DPLANT_PER_STAGE``: every RK4
    stage its own calls of the generated dynamics and contact (the substep before ``<robot>_rk4``)."""
    sources = unzip / "sources"
    compiled = [sources / f.name for f in source_set("3.0", robot) if f.compiled]
    flags = ["-isystem", str(FMI_HEADERS), "-Wno-unused-parameter", "-DPLANT_PER_STAGE",
             *(f"-D{k}={v}" for k, v in DEFINITIONS.items())]
    return compile_shared(compiled, unzip / "per_stage" / f"{ident}.so", [sources], flags)


def bench_plant(scenario, data, work: Path, quick: bool) -> dict:
    fmu = default_plant("3.0", scenario.robot.name, scenario.engine)
    joints = scenario.robot.n
    md = read_model_description(str(fmu))
    by_name = {v.name: v for v in md.modelVariables}
    n = min(data.rows - 1, 5000 if quick else 40000)
    tau = np.ascontiguousarray(data["command.tau"][:n])
    Ts = scenario.sample_time
    probe = PlantFMU(fmu)
    outputs, _ = _bind(probe, joints)
    probe.close()
    real_out = [o for o in outputs if by_name[o].type == "Float64"]
    in_vrs = [by_name[i].valueReference for i in required_inputs(joints)]
    out_vrs = [by_name[o].valueReference for o in real_out]
    repeats = 3 if quick else 5

    # C: dlopen the FMU's binary; the scenario's substep and the former default side by side
    unzip = work / f"fmu3-{md.coSimulation.modelIdentifier}"  # each FMU its own: no file of another left in it
    with zipfile.ZipFile(fmu) as z:
        z.extractall(unzip)
    binary = unzip / "binaries" / "x86_64-linux" / f"{md.coSimulation.modelIdentifier}.so"
    exe = _harness(work)

    def c_replay(parameters: dict, library: Path = binary) -> dict:
        kinds = {"Float64": "r", "Int32": "i", "Boolean": "b"}
        lines = [f"{Ts!r} {len(parameters)} {len(in_vrs)} {len(out_vrs)} {n}"]
        lines += [f"{kinds[by_name[k].type]} {by_name[k].valueReference} {float(v)!r}" for k, v in parameters.items()]
        lines += [" ".join(map(str, in_vrs)), " ".join(map(str, out_vrs))]
        lines += [" ".join(repr(x) for x in row) for row in tau.tolist()]
        inp = work / "fmu_replay.txt"
        inp.write_text("\n".join(lines) + "\n")
        return json.loads(run_tool([exe, library, md.guid, str(unzip / "resources") + "/", inp, repeats]))

    # the former substep (1e-4 s, per-stage calls), the per-stage substep at the scenario's step, and now
    # (the per-stage substep is the native plant's; another engine's former substep is its own binary's)
    native = scenario.engine == "native"
    per_stage = _per_stage_binary(unzip, scenario.robot.name, md.coSimulation.modelIdentifier) if native else binary
    former = c_replay({**scenario.plant_parameters, "integration_step": FORMER_SUBSTEP}, per_stage)
    c = c_replay(scenario.plant_parameters)
    c_step = median([r[0] for r in c["ns_per_step"]])
    c_do = median([r[1] for r in c["ns_per_step"]])
    former_do = median([r[1] for r in former["ns_per_step"]])
    staged = {}
    if native:
        per = c_replay(scenario.plant_parameters, per_stage)
        if not np.array_equal(per["final_outputs"], c["final_outputs"]):
            raise RuntimeError("plant benchmark: the fused RK4 substep and the per-stage one end in different states")
        staged_do = median([r[1] for r in per["ns_per_step"]])
        staged = {"c_doStep_per_stage_ns": staged_do, "ratio_doStep_to_per_stage": c_do / staged_do}

    # fmpy's own API (FMU3Slave.setFloat64 / doStep / getFloat64) and the PlantFMU wrapper
    def replay_fmpy():
        p = PlantFMU(fmu)
        p.setup(scenario.plant_parameters)
        s = p._slave
        t0 = time.perf_counter_ns()
        y = None
        for k in range(n):
            y = s.getFloat64(out_vrs)
            s.setFloat64(in_vrs, tau[k].tolist())
            s.doStep(k * Ts, Ts)
        dt = (time.perf_counter_ns() - t0) / n
        p.close()
        return dt, y

    def replay_wrapper():
        p = PlantFMU(fmu)
        p.setup(scenario.plant_parameters)
        p.select(list(required_inputs(joints)), outputs)
        t_read = t_step = 0
        clock = time.perf_counter_ns
        for k in range(n):
            a = clock()
            p.read()
            b = clock()
            p.step(k * Ts, Ts, tau[k])
            t_read += b - a
            t_step += clock() - b
        p.close()
        return t_read / n, t_step / n

    fm = [replay_fmpy() for _ in range(repeats)]
    fmpy_ns = median([f[0] for f in fm])
    if not np.allclose(fm[-1][1], c["final_outputs"], rtol=0, atol=1e-12):
        raise RuntimeError("plant benchmark: the C replay and the fmpy replay end in different states")
    wr = [replay_wrapper() for _ in range(repeats)]
    read_ns, step_ns = median([w[0] for w in wr]), median([w[1] for w in wr])
    return {
        "fmu": str(fmu.relative_to(fmu.parents[2])), "steps": n, "Ts_s": Ts,
        "substep_s": scenario.plant_parameters.get("integration_step"),
        "outputs_per_get": len(out_vrs),
        "c_ns_per_step": c_step, "c_doStep_ns": c_do, "c_set_get_ns": c_step - c_do,
        "former_substep_s": FORMER_SUBSTEP, "c_doStep_former_substep_ns": former_do,
        "ratio_doStep_to_former_substep": c_do / former_do,
        **staged,
        "fmpy_ns_per_step": fmpy_ns, "ratio_fmpy_to_c": fmpy_ns / c_step,
        "plantfmu_read_ns": read_ns, "plantfmu_step_ns": step_ns,
        "plantfmu_ns_per_step": read_ns + step_ns, "ratio_plantfmu_to_c": (read_ns + step_ns) / c_step,
        "note": "PlantFMU reads all master outputs (Float64, Int32 and Boolean: three get calls)",
    }
