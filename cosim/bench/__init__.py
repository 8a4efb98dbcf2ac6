"""The benchmark suite (``cosim bench``, ``make bench``): controller step, plant step, whole runs.

Everything is measured in one process, one after the other, and reported as ratios beside
the absolute times (the machines are shared and noisy; ratios drift less). Results go to
``bench/results.json`` and the table of the README to ``bench/README-table.md``, made from
that file by :func:`render_table`. ``quick=True`` is the smoke run of CI: fewer steps and
repeats, a 5 s run, written under ``build/bench/`` so the committed results stay.

Targets, stated beside what is reached (:data:`TARGETS`), so that thousands of co-simulations take
minutes: the fused controller step <= 0.6 of the former four-function step measured in the same
run, and its fast-math build <= 100 ns; the plant's doStep <= 0.15 of the former 1e-4 s substep's;
the ``paper`` run >= 300x real time with full logging and >= 500x without; ``cosim run paper
--stop-time 200`` from prompt to prompt >= 100x real time; a campaign of 2 s runs >= 100 runs/s
on 2 workers.
"""

from __future__ import annotations

import datetime as _dt
import json
import sys
from pathlib import Path

from codegen.build import ROOT

__all__ = ["TARGETS", "render_table", "run_bench"]

TARGETS = {"controller_c_ns": 200.0, "casadi_over_c": 100.0, "fused_over_four_function": 0.6,
           "fast_math_ns": 100.0, "plant_over_former_substep": 0.15, "full_log_realtime_factor": 300.0,
           "no_log_realtime_factor": 500.0, "prompt_to_prompt_realtime_factor": 100.0, "campaign_runs_per_s": 100.0}
RESULTS = ROOT / "bench" / "results.json"
TABLE = ROOT / "bench" / "README-table.md"


def _overheads(ctl: dict, plant: dict, runs: dict) -> dict:
    """Per-step cost of the co-simulation split into plant, controller, logging and the rest, us."""
    rows = runs["no_log"]["rows"]

    def split(no_log, full, plant_ns, ctl_ns):
        total = no_log["wall_s"] / rows * 1e9
        logging = (full["wall_s"] - no_log["wall_s"]) / rows * 1e9
        return {"step_total_no_log_ns": total, "plant_fmu_ns": plant_ns, "controller_ns": ctl_ns,
                "loop_rest_ns": total - plant_ns - ctl_ns, "logging_ns": logging}

    return {
        "c_loop": split(runs["no_log"], runs["full_log"], plant["c_ns_per_step"], ctl["c_ns_per_step"]),
        "python_loop_before": split(runs["before_no_log"], runs["before_full_log"], plant["plantfmu_ns_per_step"],
                                    ctl["ctypes_ns_per_step"]),
        "note": "totals include the run's setup spread over its steps; the plant and controller parts are "
                "the isolated measurements (controller in HYBRID mode, plant replaying the paper run)",
    }


def run_bench(quick: bool = False, out: Path | None = None) -> int:
    """Run the suite, write the JSON (and the README table for a full run), print the table; exit code."""
    from ..master import simulate
    from ..scenario import load_scenario
    from .controller import bench_controller, bench_robot_steps
    from .engines import bench_engines
    from .plant import bench_plant
    from .runs import bench_runs
    from .timing import machine
    from .user import bench_user

    work = ROOT / "build" / "bench"
    work.mkdir(parents=True, exist_ok=True)
    if out is None:
        out = work / "results-quick.json" if quick else RESULTS
    out = Path(out)
    try:
        scenario = load_scenario("paper")
        data, _ = simulate(scenario)
        print("controller step ...", file=sys.stderr, flush=True)
        ctl = bench_controller(scenario, data, work, quick)
        print("controller step of every robot ...", file=sys.stderr, flush=True)
        robots = bench_robot_steps(work, quick)
        print("plant step ...", file=sys.stderr, flush=True)
        plant = bench_plant(scenario, data, work, quick)
        print("whole runs ...", file=sys.stderr, flush=True)
        runs = bench_runs(scenario, quick)
        print("MuJoCo plant beside the native one ...", file=sys.stderr, flush=True)
        engines = bench_engines(work, quick)
        print("what the user waits for (cosim run, cosim campaign) ...", file=sys.stderr, flush=True)
        user = bench_user(quick)
    except (FileNotFoundError, OSError, RuntimeError) as exc:
        print(f"error: benchmark failed: {exc}", file=sys.stderr)
        return 1
    results = {
        "generated": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC"), "quick": quick,
        "machine": machine(), "targets": TARGETS,
        "controller": ctl, "robots": robots, "plant": plant, "runs": runs, "engines": engines,
        "user": user,
        "per_step": _overheads(ctl, plant, runs),
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n")
    table = render_table(results)
    if out.resolve() == RESULTS.resolve():
        TABLE.write_text(table)
        splice_readme(table)
    print(table)
    print(f"wrote {out}" + (f" and {TABLE}" if out.resolve() == RESULTS.resolve() else ""))
    return 0


README = ROOT / "README.md"
_MARKS = ("<!-- bench:start (written by make bench) -->", "<!-- bench:end -->")


def splice_readme(table: str, readme: Path = README) -> bool:
    """Replace the README's text between the bench markers with ``table``; False if no markers."""
    text = readme.read_text()
    start, end = text.find(_MARKS[0]), text.find(_MARKS[1])
    if start < 0 or end < start:
        return False
    readme.write_text(text[:start + len(_MARKS[0])] + "\n" + table.rstrip() + "\n" + text[end:])
    return True


def _t(ns: float) -> str:
    """A time in ns with a readable unit."""
    if ns >= 1e9:
        return f"{ns / 1e9:.2f} s"
    if ns >= 1e6:
        return f"{ns / 1e6:.1f} ms"
    if ns >= 1e3:
        return f"{ns / 1e3:.1f} µs"
    return f"{ns:.0f} ns"


def _met(ok: bool) -> str:
    return "met" if ok else "**missed**"


def _engine_rows(e: dict | None) -> list[str]:
    """Rows of the MuJoCo plant beside the native one (:mod:`cosim.bench.engines`); none in older results."""
    if not e:
        return []
    rows = []
    for c in e["cases"]:
        p = c["plant"]
        rows += [f"| plant doStep 1 ms, `{c['scenario']}` ({c['joints']} joints) on the {c['engine']} plant, from C | "
                 f"{_t(p['c_doStep_ns'])} | {c['doStep_ratio']:.1f}× native `paper` | |",
                 f"| `{c['scenario']}` run on the {c['engine']} plant ({e['simulated_s']:.0f} s simulated), C loop, no "
                 f"logging | {c['run_wall_s']:.2f} s | **{c['realtime_factor']:.1f}× real time**, "
                 f"{c['run_ratio']:.1f}× native `paper`'s wall time | |"]
    return rows


def _user_parts(run: dict, campaign: dict) -> list[str]:
    """Rows of where the prompt-to-prompt time goes (:func:`cosim.bench.user.phases`), and of a campaign's runs."""
    rows = []
    ph = run.get("phases")
    if ph:
        rows.append(f"| same, its parts in a fresh interpreter: Python start {ph['python']:.2f} s, imports "
                    f"{ph['imports']:.2f} s, run {ph['run_log']:.2f} s with the log / {ph['run_no_log']:.2f} s "
                    "without, "
                    f"summary {ph['summary']:.2f} s, figures {ph['figures']:.2f} s, report "
                    f"{ph['report']:.3f} s | {ph['without_log_s']:.1f} s without the log | "
                    f"{ph['without_log_realtime_factor']:.0f}× real time without the log | |")
    if "runs_wall_s" in campaign:
        rows.append(f"| same campaign, its runs alone (first submission to last row, batches of runs per task) | "
                    f"{campaign['runs_wall_s']:.1f} s | {campaign['runs_phase_per_s']:.0f} runs/s | |")
    return rows


def render_table(r: dict) -> str:
    """The README table (markdown) from a results dictionary."""
    c, p, w, m, tg = r["controller"], r["plant"], r["runs"], r["machine"], r["targets"]
    fl = c["flops"]
    lines = [
        f"Measured {r['generated']} on {m['cpu_model']} ({m['cpus']} CPUs"
        + (f", {m['hypervisor']} VM" if m.get("hypervisor") else "") + f"), {m['compiler']}, Python {m['python']}"
        + (" — quick run" if r.get("quick") else "") + ". Regenerate with `make bench`.",
        "",
        "| what | time | ratio | target |",
        "|---|---|---|---|",
        f"| controller step in C (hybrid mode: observer + residual + supervisor + hybrid law + identification), "
        f"median of {len(c['c_repeats_ns'])} × {c['c_steps_per_repeat']:.0e} steps | {_t(c['c_ns_per_step'])} | 1 | "
        f"≤ {tg['controller_c_ns']:.0f} ns: {_met(c['c_ns_per_step'] <= tg['controller_c_ns'])} |",
        f"| same step, CasADi `Function` calls from Python | {_t(c['casadi_python_ns_per_step'])} | "
        f"{c['ratio_casadi_to_c']:.0f}× C | ≥ {tg['casadi_over_c']:.0f}×: "
        f"{_met(c['ratio_casadi_to_c'] >= tg['casadi_over_c'])} |",
        f"| same step, plain numpy | {_t(c['numpy_ns_per_step'])} | {c['ratio_numpy_to_c']:.0f}× C | |",
        f"| same step, C library through the ctypes binding | {_t(c['ctypes_ns_per_step'])} | "
        f"{c['ratio_ctypes_to_c']:.1f}× C | |",
        f"| operations of the generated code per step (CasADi's SX algorithm) | {fl['arithmetic']} arithmetic + "
        f"{fl['transcendental']} sin/cos/sqrt/exp | lower bound ≈ "
        + (f"{_t(c['lower_bound_ns'])} ({c['c_ns_per_step'] / c['lower_bound_ns']:.1f}× above)"
           if c.get("lower_bound_ns") else "n/a") + " | |",
        f"| same, as generated now: the fused step, observer included (CSE across the laws) | "
        f"{c['flops_fused_step']['arithmetic']} + {c['flops_fused_step']['transcendental']} | lower bound ≈ "
        + (_t(c["lower_bound_fused_ns"]) if c.get("lower_bound_fused_ns") else "n/a") + " | |",
    ]
    v = c["c_variants"]
    fast_ok = v["fused_fast_math"]["ns_per_step"] <= tg["fast_math_ns"]
    fused_ok = v["fused"]["ratio_to_four_function"] <= tg["fused_over_four_function"]
    lines += [
        f"| former four-function step (every law its own generated function), same run | "
        f"{_t(v['four_function']['ns_per_step'])} | 1 | |",
        f"| fused step (`<robot>_step`: observer, residual, eq. (8), laws, identification as one function; "
        f"θ an input) | "
        f"{_t(v['fused']['ns_per_step'])} | {v['fused']['ratio_to_four_function']:.2f} | ≤ "
        f"{tg['fused_over_four_function']}: {_met(fused_ok)} |",
        f"| fused step, its generated file alone with `-O3 -march=native -ffast-math` (outputs within 1e-12 of "
        f"the strict build: tests/test_fused_step.py) | {_t(v['fused_fast_math']['ns_per_step'])} | "
        f"{v['fused_fast_math']['ratio_to_four_function']:.2f} | ≤ {tg['fast_math_ns']:.0f} ns: {_met(fast_ok)} |",
    ]
    for name, x in r.get("robots", {}).items():
        xf, xs, xm = (x["variants"][k] for k in ("fused", "four_function", "fused_fast_math"))
        lines.append(f"| controller step in C, robot `{name}` ({x['joints']} joints, hybrid mode, arm held still): "
                     f"four-function / fused / fused fast-math | {_t(xs['ns_per_step'])} / "
                     f"{_t(xf['ns_per_step'])} / {_t(xm['ns_per_step'])} | 1 / "
                     f"{xf['ratio_to_four_function']:.2f} / {xm['ratio_to_four_function']:.2f} | |")
    plant_ok = p["ratio_doStep_to_former_substep"] <= tg["plant_over_former_substep"]
    lines += [
        f"| plant `doStep` 1 ms with the former substep {p['former_substep_s']:g} s (10 RK4 substeps, each stage "
        f"its own calls of the generated dynamics and contact), same run | "
        f"{_t(p['c_doStep_former_substep_ns'])} | 1 | |",
        *([f"| same, the per-stage calls at the substep of now ({p['substep_s']:g} s), same run | "
           f"{_t(p['c_doStep_per_stage_ns'])} | fused `<robot>_rk4` {p['ratio_doStep_to_per_stage']:.2f} of it | |"]
          if "c_doStep_per_stage_ns" in p else []),
        f"| plant FMU step from C (set τ + `fmi3DoStep` 1 ms = {round(p['Ts_s'] / p['substep_s'])} fused RK4 substeps "
        f"+ get {p['outputs_per_get']} outputs) | {_t(p['c_ns_per_step'])} (doStep {_t(p['c_doStep_ns'])}) | "
        f"doStep {p['ratio_doStep_to_former_substep']:.3f} | ≤ {tg['plant_over_former_substep']}: {_met(plant_ok)} |",
        f"| same, fmpy's `setFloat64` + `doStep` + `getFloat64` | {_t(p['fmpy_ns_per_step'])} | "
        f"{p['ratio_fmpy_to_c']:.1f}× C | |",
        f"| same, `PlantFMU.step` + `.read` (the Python loop's calls) | {_t(p['plantfmu_ns_per_step'])} | "
        f"{p['ratio_plantfmu_to_c']:.1f}× C | |",
    ]
    for key, label in (("no_log", "no logging"), ("full_log", "full 1 kHz MCAP logging (CDR, the default)")):
        x = w[key]
        goal = tg[f"{key}_realtime_factor"]
        target = f"≥ {goal:.0f}× real time: {_met(x['realtime_factor'] >= goal)}"
        lines.append(f"| `{w['scenario']}` run ({w['simulated_s']:.0f} s simulated), C loop, {label} | "
                     f"{x['wall_s']:.2f} s | **{x['realtime_factor']:.0f}× real time** | {target} |")
    lines += _encoding_rows(w)
    for key, label in (("before_no_log", "no logging"), ("before_full_log", "full logging")):
        x = w[key]
        now = w[key.removeprefix("before_")]
        lines.append(f"| same, the former path (Python loop, `add_message` per message), {label} | "
                     f"{x['wall_s']:.2f} s | "
                     f"{x['realtime_factor']:.0f}× real time; now {x['wall_s'] / now['wall_s']:.1f}× faster | |")
    lines += _engine_rows(r.get("engines"))
    u = r.get("user")
    if u:
        ur, uc = u["run"], u["campaign"]
        lines += [
            f"| `{ur['command']}` from prompt to prompt (start-up, run, summary, figures, report) | "
            f"{ur['wall_s']:.1f} s | **{ur['realtime_factor']:.0f}× real time** | ≥ "
            f"{tg['prompt_to_prompt_realtime_factor']:.0f}×: "
            f"{_met(ur['realtime_factor'] >= tg['prompt_to_prompt_realtime_factor'])} |",
            f"| `{uc['command']}`: {uc['runs']} runs of 2 s, cluster start to statistics | {uc['wall_s']:.1f} s | "
            f"**{uc['runs_per_s']:.0f} runs/s** | ≥ {tg['campaign_runs_per_s']:.0f} runs/s: "
            f"{_met(uc['runs_per_s'] >= tg['campaign_runs_per_s'])} |",
        ]
        lines += _user_parts(ur, uc)
    b = w["batch"]
    lines.append(f"| batch of {b['runs']} runs in one process, per run | {b['s_per_run_no_log']:.2f} s no log, "
                 f"{b['s_per_run_full_log']:.2f} s full log | {b['realtime_factor_no_log']:.0f}× / "
                 f"{b['realtime_factor_full_log']:.0f}× real time | |")
    lg = w["logging"]
    lines += [
        "",
        "Per control step (1 ms simulated), where the time goes (plant and controller measured alone, so the rest "
        "is the difference and carries the noise of both):",
        "",
        "| loop | total (no log) | plant FMU | controller | rest of loop | logging (encoding + MCAP) |",
        "|---|---|---|---|---|---|",
    ]
    for key, label in (("c_loop", "C inner loop (now)"), ("python_loop_before", "Python loop (before)")):
        s = r["per_step"][key]
        rest = s["loop_rest_ns"]
        lines.append(f"| {label} | {_t(s['step_total_no_log_ns'])} | {_t(s['plant_fmu_ns'])} | "
                     f"{_t(s['controller_ns'])} | {_t(rest) if rest > 0 else '≈ 0 (within noise)'} | "
                     f"{_t(s['logging_ns'])} |")
    lines += [
        "",
        f"Logging the {lg['messages']} messages of the run's five topics (the finished run's data, 1000 rows a "
        f"block): CDR encoding {lg['encode_cdr_ns_per_message']:.0f} ns/message (`cdr_records`, C) against "
        f"JSON {lg['encode_json_ns_per_message']:.0f} ns/message (`json_rows`, C); the whole log writer "
        f"{lg['write_cdr_ns_per_message']:.0f} ns/message in CDR (encoding, framing, zstd −3) against "
        f"{lg['write_json_ns_per_message']:.0f} in JSON (zstd 1) and {lg['mcap_ns_per_message_add_message']:.0f} "
        f"for the JSON MCAP framing alone with `Writer.add_message`; the 3D topics (50 Hz) "
        f"{lg['scene_3d_s'] / lg['rows'] * 1e9:.0f} ns per 1 ms step.",
        "",
    ]
    return "\n".join(lines)


def _encoding_rows(w: dict) -> list[str]:
    """The logged run in the other encoding and without the 3D topics, beside the default's."""
    full = w["full_log"]
    rows = []
    for key, label in (("full_log_json", "full logging in JSON (`--log-encoding json`)"),
                       ("full_log_no_3d", "full logging in CDR without the 3D topics")):
        x = w.get(key)
        if x:
            rows.append(f"| same, {label} | {x['wall_s']:.2f} s | {x['realtime_factor']:.0f}× real time; "
                        f"{x['wall_s'] / full['wall_s']:.2f}× the default's wall time, "
                        f"{x['mcap_bytes'] / full['mcap_bytes']:.2f}× its file ({full['mcap_bytes'] / 1e6:.1f} MB) | |")
    return rows
