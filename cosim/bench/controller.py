"""Benchmark of one controller step: compiled C, CasADi from Python, numpy, and the ctypes binding.

"One step" is the controller's whole per-sample work in the HYBRID mode of the ``paper``
scenario (the costliest mode): velocity observer, residual of eq. (5), supervisor, hybrid
law of eqs. (11)-(17) and contact identification. The same steps are replayed from the
same state in four ways, and their torques are checked against each other before timing,
so the comparison is of equal work:

* C: ``sensorless_step`` of the controller sources built into a harness
  (``cosim/bench/c/controller_bench.c``, same flags as the library), >= 1e6 steps a repeat, in
  three builds side by side (:data:`STEP_VARIANTS`): the former four-function step, the fused
  step (the default), and the fused step's generated file with ``-march=native -ffast-math``;
* CasADi: the same sequence of ``casadi.Function`` calls of :func:`symbolic.functions.build`
  from Python, with the supervisor in Python;
* numpy: the 2R laws written out in closed form (:class:`NumpyController`);
* ctypes: :meth:`codegen.binding.Controller.step`, one call per step.
"""

from __future__ import annotations

import ctypes as C
import json
import math
import struct
from pathlib import Path

import casadi as ca
import numpy as np

from codegen.binding import Controller, ControllerConfig, Mode
from codegen.build import GENERATED, ROOT, STEP_FLAGS, VARIANTS, WARNINGS, controller_sources, robot_define
from codegen.generate import fused_step
from codegen.robot_file import bundled_robots, load_robot
from symbolic.laws import observer_gains

from .timing import cpu_mhz, median, run_tool, time_per_call

__all__ = ["CasadiController", "NumpyController", "bench_controller", "bench_robot_steps", "flop_count"]

HERE = Path(__file__).resolve().parent
#: Replayed window: 1000 steps from this sample of the paper run (the HYBRID phase starts near 3.1 s).
WINDOW_START, WINDOW = 5000, 1000
TRANSCENDENTAL = {"OP_SIN", "OP_COS", "OP_TAN", "OP_EXP", "OP_LOG", "OP_POW", "OP_CONSTPOW", "OP_SQRT", "OP_ATAN2",
                  "OP_ASIN", "OP_ACOS", "OP_ATAN", "OP_SINH", "OP_COSH", "OP_TANH"}
NOT_OPS = {"OP_CONST", "OP_INPUT", "OP_OUTPUT", "OP_PARAMETER", "OP_ASSIGN"}


def flop_count(functions: list[ca.Function]) -> dict:
    """Operations of the SX algorithms of ``functions`` (with CSE, as generated): arithmetic and transcendental."""
    names = {getattr(ca, n): n for n in dir(ca) if n.startswith("OP_")}
    arith = trans = 0
    for f in functions:
        for i in range(f.n_instructions()):
            name = names.get(f.instruction_id(i), "?")
            if name in NOT_OPS:
                continue
            if name in TRANSCENDENTAL:
                trans += 1
            else:
                arith += 1
    return {"arithmetic": arith, "transcendental": trans, "total": arith + trans}


# ---- the step in CasADi, from Python ---------------------------------------------------------
class CasadiController:
    """The C layer's HYBRID-mode step, as calls of the symbolic ``casadi.Function`` objects."""

    def __init__(self, laws: dict[str, ca.Function], cfg: ControllerConfig, state: dict):
        self.f = laws
        self.c = cfg
        self.s = {k: (np.array(v, dtype=float) if isinstance(v, list) else v) for k, v in state.items()}

    def step(self, t: float, q):
        c, s, f = self.c, self.s, self.f
        qn, vn = f["velocity_observer"](q, s["q_hat"], s["v_hat"], s["tau"], s["r"], c.observer_omega, c.Ts, c.theta)
        s["q_hat"], s["v_hat"] = qn, vn
        integ, r = f["residual_step"](q, vn, s["tau"], s["r"], s["integral"], c.K, c.Ts, c.theta)
        s["integral"], s["r"] = integ, r
        rv = np.asarray(r).ravel()
        link = 2 if abs(rv[1]) > c.threshold else (1 if abs(rv[0]) > c.threshold else 0)
        s["detected_link"] = max(s["detected_link"], link)
        phase = 2 * math.pi * c.s_frequency * (t - s["t_switch"])
        s_d = c.s_amplitude * math.sin(phase)
        ds_d = c.s_amplitude * 2 * math.pi * c.s_frequency * math.cos(phase)
        tau, _sv, _fv, xi = f["hybrid_torque"](q, vn, r, s_d, ds_d, c.f_d, s["xi"], c.gains, c.Ts, c.theta)
        s["xi"], s["tau"] = xi, tau
        f["identify_internal"](q, r, c.threshold, c.theta)
        return tau


# ---- the step in numpy, closed forms of the 2R arm -----------------------------------------------
class NumpyController:
    """The same step with the planar 2R arm's terms written out (q = 0 hanging down, relative angles)."""

    def __init__(self, cfg: ControllerConfig, state: dict):
        self.c = cfg
        m1, m2, l1, l2, I1, I2, h1, h2, g0 = cfg.theta
        self.th = (m1, m2, l1, l2, I1, I2, h1, h2, g0)
        self.l1g, self.l2g = observer_gains(cfg.observer_omega, cfg.Ts)
        self.s = {k: (np.array(v, dtype=float) if isinstance(v, list) else v) for k, v in state.items()}
        self.K = np.asarray(cfg.K)

    def terms(self, q, v):
        """M (kg m^2), c + g (N m), alpha of eq. (4) (N m) and momentum p (kg m^2/s) at (q, v)."""
        m1, m2, l1, _l2, I1, I2, h1, h2, g0 = self.th
        c2, s2 = math.cos(q[1]), math.sin(q[1])
        s1, s12 = math.sin(q[0]), math.sin(q[0] + q[1])
        a = m2 * l1 * h2
        M = np.array([[I1 + I2 + m1 * h1**2 + m2 * (l1**2 + h2**2) + 2 * a * c2, I2 + m2 * h2**2 + a * c2],
                      [I2 + m2 * h2**2 + a * c2, I2 + m2 * h2**2]])
        b = a * s2
        cor = np.array([-b * (2 * v[0] * v[1] + v[1] ** 2), b * v[0] ** 2])
        g = np.array([m1 * g0 * h1 * s1 + m2 * g0 * (l1 * s1 + h2 * s12), m2 * g0 * h2 * s12])
        alpha = g + np.array([0.0, b * (v[0] ** 2 + v[0] * v[1])])
        return M, cor + g, alpha, M @ v

    def step(self, t: float, q):
        c, s = self.c, self.s
        q = np.asarray(q, dtype=float)
        M, cg, _, _ = self.terms(s["q_hat"], s["v_hat"])
        acc = np.linalg.solve(M, s["tau"] + s["r"] - cg)
        v_pred = s["v_hat"] + c.Ts * acc
        q_pred = s["q_hat"] + c.Ts * v_pred
        err = q - q_pred
        s["q_hat"], s["v_hat"] = q_pred + self.l1g * err, v_pred + self.l2g * err
        v = s["v_hat"]
        M, cg, alpha, p = self.terms(q, v)
        s["integral"] = s["integral"] + c.Ts * (alpha - s["tau"] - s["r"])
        r = self.K * (s["integral"] + p)
        s["r"] = r
        link = 2 if abs(r[1]) > c.threshold else (1 if abs(r[0]) > c.threshold else 0)
        s["detected_link"] = max(s["detected_link"], link)
        # hybrid law, eqs. (11)-(17)
        f = math.hypot(r[0], r[1])
        r_hat = r / f
        T = np.array([-r_hat[1], r_hat[0]])
        sv = T @ v / (T @ T)
        phase = 2 * math.pi * c.s_frequency * (t - s["t_switch"])
        s_d = c.s_amplitude * math.sin(phase)
        ds_d = c.s_amplitude * 2 * math.pi * c.s_frequency * math.cos(phase)
        xi = s["xi"] + c.Ts * np.array([s_d - sv, c.f_d - f])
        k_ps, k_is, k_pf, k_if = c.gains
        u_s = ds_d + k_ps * (s_d - sv) + k_is * xi[0]
        u_f = c.f_d + (k_pf - 1) * (c.f_d - f) + k_if * xi[1]
        tau = (M @ T) * u_s - r_hat * u_f + cg
        s["xi"], s["tau"] = xi, tau
        self.identify(q, r, link)
        return tau

    def identify(self, q, r, link: int):
        """Internal-contact estimate on ``link`` (Sect. III): [link, d, F_n, F_t, moment, identifiable]."""
        _, _, l1, l2, *_ = self.th
        if link == 2:
            A = np.array([[l1 * math.cos(q[1]), 1.0], [0.0, 1.0]])
            ata = A.T @ A
            scaled = ata * np.array([[1.0, l2], [l2, l2**2]])
            tr, det = scaled[0, 0] + scaled[1, 1], np.linalg.det(scaled)
            ok = 0.5 * (tr - math.sqrt(max(tr**2 - 4 * det, 0.0))) > (0.02 * l2) ** 2
            x = np.linalg.solve(ata + (0.0 if ok else 1.0) * np.eye(2), A.T @ r)
            d = x[1] / (x[0] if x[0] != 0 else 1.0)
            return [2, d, x[0], 0.0, r[1], float(ok)]
        if link == 1:
            return [1, r[0] / 2, 0.0, 0.0, r[0], 0.0]
        return [0, 0.0, 0.0, 0.0, 0.0, 0.0]


# ---- inputs: a real window of the paper run --------------------------------------------------------
def _window(scenario, data):
    """Controller snapshot at WINDOW_START (replayed through ctypes) and the readings of the window."""
    q = np.ascontiguousarray(data["state.q_meas"])
    ctl = Controller(scenario.controller)
    Ts = scenario.controller.Ts
    for k in range(WINDOW_START):
        ctl.step(k * Ts, q[k])
    snap = C.string_at(C.addressof(ctl.state), C.sizeof(ctl.state))
    st = ctl.state
    state = {name: list(getattr(st, name)) for name in ("q_hat", "v_hat", "integral", "r", "tau", "xi")}
    state.update(t_switch=st.t_switch, detected_link=st.detected_link, mode=st.mode)
    return snap, state, q[WINDOW_START:WINDOW_START + WINDOW], WINDOW_START * Ts


def _build_harness(out_dir: Path, robot: str, variant: str | None) -> Path:
    """The harness over ``robot``'s controller as the library builds it (``variant`` of
    :data:`codegen.build.VARIANTS`, None the default): the fused step's file with its own flags."""
    exe = out_dir / f"{robot}_controller_bench_{variant or 'fused'}"
    common, step_only = VARIANTS[variant] if variant else ([], [])
    *layer, laws, step = controller_sources(robot)
    base = ["cc", *WARNINGS, "-Wno-unused-parameter", "-O2", robot_define(robot), f"-I{ROOT / 'codegen' / 'c'}",
            f"-I{GENERATED}", *common]
    step_obj = out_dir / f"{robot}_step_{variant or 'fused'}.o"
    run_tool([*base, *STEP_FLAGS, *step_only, "-c", str(step), "-o", str(step_obj)])
    run_tool([*base, str(HERE / "c" / "controller_bench.c"), *map(str, layer), str(laws), str(step_obj), "-o", str(exe),
              "-lm"])
    return exe


#: The builds of the step timed side by side: the former four-function step, the fused step
#: (the library's default), the fused step's file with -march=native -ffast-math.
STEP_VARIANTS = {"four_function": "separate", "fused": None, "fused_fast_math": "fast"}


def _time_harness(work: Path, robot: str, snap: bytes, qw: np.ndarray, t0: float, quick: bool) -> dict:
    """Each of :data:`STEP_VARIANTS` replaying ``qw`` from the state ``snap``, by variant: ns per step
    of every repeat, the last torque and the statuses. The repeats alternate between the variants
    (one repeat of each in turn), so that a shared machine's drift falls on all of them alike;
    ``ratio_to_four_function`` is the median of the per-round ratios."""
    exes = {name: _build_harness(work, robot, v) for name, v in STEP_VARIANTS.items()}
    inp = work / f"{robot}_controller_window.bin"
    inp.write_bytes(struct.pack("<id", len(qw), t0) + snap + np.ascontiguousarray(qw).astype("<f8").tobytes())
    steps, repeats = (100_000, 5) if quick else (400_000, 15)
    steps = max(20_000, steps * 4 // qw.shape[1] ** 2)  # about the same time per repeat for every robot
    rounds = [{name: json.loads(run_tool([exe, inp, steps, 1])) for name, exe in exes.items()} for _ in range(repeats)]
    out = {}
    for name in exes:
        runs = [r[name] for r in rounds]
        out[name] = {"ns_per_step": [r["ns_per_step"][0] for r in runs], "steps": steps,
                     "bad_status": sum(r["bad_status"] for r in runs), "tau_after_window": runs[-1]["tau_after_window"],
                     "ratio_to_four_function": median([r[name]["ns_per_step"][0] / r["four_function"]["ns_per_step"][0]
                                                       for r in rounds])}
    return out


def _check_harness(harness: dict, tau: list, atol: float, robot: str) -> None:
    for name, h in harness.items():
        if h["bad_status"] or not np.allclose(h["tau_after_window"], tau, rtol=0, atol=atol):
            raise RuntimeError(f"controller harness ({name}) of {robot} disagrees with the library: {h}")


def _held_window(robot: str):
    """A HYBRID-mode window of ``robot``'s controller: the arm held still (constant readings) while
    computed torque pulls it towards a target 0.2 rad away, so the residual reads the holding torque
    as a contact, detects, and switches once quasi-static. Returns the state snapshot, the readings,
    the window's start time and the last torque of the window through ctypes (the check)."""
    params = load_robot(robot)
    n = params.n
    limits = getattr(params, "joint_limits", ())
    q0 = np.array([0.5 * (lo + hi) for lo, hi in limits]) if limits else 0.3 + 0.1 * np.arange(n)
    cfg = ControllerConfig(theta=params.vector(), Ts=1e-3, K=[50.0] * n, threshold=1e-4, q_d=list(q0 + 0.2),
                           Kp=[9.0] * n, Kd=[6.0] * n, v_threshold=0.015, dwell=0.05, f_d=0.2, s_amplitude=0.1,
                           s_frequency=0.1, gains=[2.0, 1.0, 0.1, 0.1], observer_omega=120.0, contact_model="tip",
                           robot=robot)
    ctl, k = Controller(cfg), 0
    while ctl.step(k * cfg.Ts, q0).mode != Mode.HYBRID:
        k += 1
        if k > 5000:
            raise RuntimeError(f"controller benchmark: {robot} never reached HYBRID mode")
    k += 1
    snap = C.string_at(C.addressof(ctl.state), C.sizeof(ctl.state))
    qw = np.tile(q0, (WINDOW, 1))
    last = [list(ctl.step((k + j) * cfg.Ts, q0).tau) for j in range(WINDOW)][-1]
    return snap, qw, k * cfg.Ts, last


def bench_robot_steps(work: Path, quick: bool) -> dict:
    """The C step in HYBRID mode for every bundled robot (planar and spatial), by robot name."""
    out = {}
    for robot in bundled_robots():
        snap, qw, t0, last = _held_window(robot)
        h = _time_harness(work, robot, snap, qw, t0, quick)
        _check_harness(h, last, 1e-9, robot)
        out[robot] = {"joints": qw.shape[1], "c_ns_per_step": median(h["fused"]["ns_per_step"]),
                      "c_repeats_ns": h["fused"]["ns_per_step"], "c_steps_per_repeat": h["fused"]["steps"],
                      "variants": {name: {"ns_per_step": median(v["ns_per_step"]),
                                          "ratio_to_four_function": v["ratio_to_four_function"]}
                                   for name, v in h.items()}}
    return out


def bench_controller(scenario, data, work: Path, quick: bool) -> dict:
    """All four timings, the flop count and the check that the four computed the same torques."""
    from symbolic.functions import build

    snap, state, qw, t0 = _window(scenario, data)
    cfg = scenario.controller
    Ts = cfg.Ts
    if state["mode"] != 2:
        raise RuntimeError(f"benchmark window is not in HYBRID mode (mode {state['mode']})")
    robot = scenario.robot.name
    laws = {f.name().removeprefix(f"{robot}_"): f for f in build(load_robot(robot))["laws"]}
    per_step = [laws[n] for n in ("velocity_observer", "residual_step", "hybrid_torque", "identify_internal")]

    def ctypes_run():
        ctl = Controller(cfg)
        C.memmove(C.addressof(ctl.state), snap, len(snap))
        return ctl

    # equal work: every implementation's torque over the whole window against the C library's
    ref = ctypes_run()
    tau_c = np.array([list(ref.step(t0 + j * Ts, qw[j]).tau) for j in range(WINDOW)])
    cas, npc = CasadiController(laws, cfg, dict(state)), NumpyController(cfg, dict(state))
    tau_cas = np.array([np.asarray(cas.step(t0 + j * Ts, qw[j])).ravel() for j in range(WINDOW)])
    tau_np = np.array([npc.step(t0 + j * Ts, qw[j]) for j in range(WINDOW)])
    scale = np.abs(tau_c).max()
    check = {"max_abs_diff_casadi_Nm": float(np.abs(tau_cas - tau_c).max()),
             "max_abs_diff_numpy_Nm": float(np.abs(tau_np - tau_c).max()), "tau_scale_Nm": float(scale)}
    for key in ("max_abs_diff_casadi_Nm", "max_abs_diff_numpy_Nm"):
        if not check[key] <= 1e-9 * max(scale, 1.0):
            raise RuntimeError(f"controller benchmark: implementations disagree ({key} = {check[key]:.3g} N m)")

    # C harness
    variants = _time_harness(work, robot, snap, qw, t0, quick)
    _check_harness(variants, tau_c[-1], 1e-12, robot)
    harness = variants["fused"]
    steps = harness["steps"]
    c_ns = median(harness["ns_per_step"])

    # Python-side timings: each replays the window from the snapshot
    n_py = 300 if quick else 2000
    reps = 3 if quick else 5

    def replay(make, call):
        def run(n):
            obj = make()
            for j in range(n):
                call(obj, t0 + (j % WINDOW) * Ts, qw[j % WINDOW])
        return run

    cas_ns = time_per_call(replay(lambda: CasadiController(laws, cfg, dict(state)), lambda o, t, q: o.step(t, q)),
                           min(n_py, WINDOW), reps)
    np_ns = time_per_call(replay(lambda: NumpyController(cfg, dict(state)), lambda o, t, q: o.step(t, q)),
                          min(n_py, WINDOW), reps)
    qw_lists = qw.tolist()

    def ctypes_loop(n):
        ctl = ctypes_run()
        for j in range(n):
            ctl.step(t0 + j * Ts, qw_lists[j])

    ct_ns = time_per_call(ctypes_loop, WINDOW, reps * 4)
    # as generated: the fused step, the observer inside it (at q_hat, v_hat: only theta's terms in common)
    flops, fused = flop_count(per_step), flop_count([fused_step(list(laws.values()), robot)])
    mhz = cpu_mhz()

    def bound_ns(ops):  # scalar code: 2 arithmetic operations per cycle, ~20 cycles per libm call
        return (ops["arithmetic"] / 2 + 20 * ops["transcendental"]) / (mhz * 1e-3) if mhz else None

    return {
        "scenario": scenario.name, "mode": "hybrid", "window": [WINDOW_START, WINDOW],
        "functions_per_step": [f.name() for f in per_step],
        "c_ns_per_step": c_ns, "c_repeats_ns": harness["ns_per_step"], "c_steps_per_repeat": steps,
        "c_variants": {name: {"ns_per_step": median(v["ns_per_step"]), "repeats_ns": v["ns_per_step"],
                              "ratio_to_four_function": v["ratio_to_four_function"]} for name, v in variants.items()},
        "casadi_python_ns_per_step": cas_ns, "numpy_ns_per_step": np_ns, "ctypes_ns_per_step": ct_ns,
        "ratio_casadi_to_c": cas_ns / c_ns, "ratio_numpy_to_c": np_ns / c_ns, "ratio_ctypes_to_c": ct_ns / c_ns,
        "flops": flops, "flops_fused_step": fused, "cpu_mhz": mhz,
        "lower_bound_ns": bound_ns(flops), "lower_bound_fused_ns": bound_ns(fused),
        "lower_bound_model": "arithmetic/2 + 20*transcendental cycles at cpu_mhz",
        "check": check,
    }
