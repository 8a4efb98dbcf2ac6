"""Files of an identification: the identified robot file, identify.md, identify.json and the validation plot.

Writing and plotting only; every number comes from :class:`.procedure.Identification`.
The robot file has the plant robot's name (so the same controller library runs it), its
lengths and gravity, the identified masses, centres of mass and inertias, and a
``[friction]`` table; a scenario uses it with ``controller.robot = "<file>"``.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from symbolic.parameters import ArmParameters
from symbolic.regressor import PI_FIELDS, pi_names
from symbolic.spatial_parameters import SpatialParameters
from symbolic.spatial_regressor import SPATIAL_PI_FIELDS, spatial_pi_names

from ..run import write_atomic
from .procedure import Identification
from .thresholds import NOISE_VELOCITIES

__all__ = ["FILES", "robot_toml", "spatial_urdf", "write_identification"]

#: Every identification writes these; a spatial arm's identified.toml names identified.urdf beside it.
FILES = ("identified.toml", "identify.md", "identify.json", "validation_torque.png")


def robot_toml(robot: ArmParameters, comment: str) -> str:
    """A robot file's text for ``robot`` (planar, with its friction)."""
    lines = [f"# {line}" for line in comment.splitlines()]
    lines += [f'name = "{robot.name}"', f"g0 = {robot.g0!r}", ""]
    for link in robot.links:
        lines += ["[[links]]", f"m = {link.m!r}       # kg", f"l = {link.l!r}       # m",
                  f"I = {link.I!r}       # kg m^2 about the centre of mass", f"h = {link.h!r}       # m", ""]
    lines += _friction_lines(robot)
    return "\n".join(lines)


def _friction_lines(robot) -> list[str]:
    f = robot.friction
    return ["[friction]              # tau_f = b dq + c tanh(dq / velocity)",
            f"viscous = {list(f.viscous)!r}  # N m s/rad", f"coulomb = {list(f.coulomb)!r}  # N m",
            f"velocity = {f.velocity!r}  # rad/s: the compensation's smoothing (identify.md)", ""]


def spatial_urdf(robot: SpatialParameters) -> str:
    """``robot``'s URDF with every moving link's inertial replaced by its values (COM, inertia about it)."""
    tree = ET.fromstring(robot.urdf)
    for link in robot.links:
        el = tree.find(f"link[@name='{link.name}']")
        for old in el.findall("inertial"):
            el.remove(old)
        inertial = ET.SubElement(el, "inertial")
        ET.SubElement(inertial, "origin", {"xyz": " ".join(repr(v) for v in link.com), "rpy": "0 0 0"})
        ET.SubElement(inertial, "mass", {"value": repr(link.mass)})
        ixx, ixy, ixz, iyy, iyz, izz = link.inertia
        ET.SubElement(inertial, "inertia", {"ixx": repr(ixx), "ixy": repr(ixy), "ixz": repr(ixz), "iyy": repr(iyy),
                                            "iyz": repr(iyz), "izz": repr(izz)})
    ET.indent(tree)
    return ET.tostring(tree, encoding="unicode") + "\n"


def _spatial_toml(robot: SpatialParameters, comment: str) -> str:
    lines = [f"# {line}" for line in comment.splitlines()]
    lines += [f'name = "{robot.name}"', 'urdf = "identified.urdf"  # identified inertials, the plant\'s kinematics',
              f'root = "{robot.root}"', f'tip = "{robot.tip}"', f"g0 = {robot.g0!r}", "", *_friction_lines(robot)]
    return "\n".join(lines)


def _row(cells) -> str:
    return "| " + " | ".join(cells) + " |"


def _percent(estimate, truth) -> str:
    return f"{100 * (estimate - truth) / truth:+.2f} %" if abs(truth) > 1e-12 else f"{estimate:+.3g} (truth 0)"


def _markdown(ident: Identification, scenario_name: str) -> str:
    n = ident.robot.n
    truth_b = ident.base.of(ident.truth)
    names, units = _names_units(ident.robot)
    L = [f"# Identification of the `{scenario_name}` plant", "",
         f"Excitation: {ident.excitation.a.shape[1]} harmonics per joint, period {ident.excitation.period:g} s, "
         f"{ident.records[0].t[-1] + ident.records[0].t[1]:g} s run; condition number of the stacked base regressor "
         f"**{ident.fit.cond:.1f}** ({len(ident.samples.tau) // n} windows). "
         "Velocity from zero-phase filtered encoders: RMS error "
         f"{', '.join(f'{e:.2g}' for e in ident.samples.dq_error)} rad/s against the plant's truth.", "",
         "## Base parameters (what the joint torques determine)", "",
         _row(["base parameter", "truth", "identified", "std", "error"]), _row(["---"] * 5)]
    for name, t, e, s in zip(ident.base.names, truth_b, ident.fit.beta, ident.fit.std, strict=True):
        L.append(_row([f"`{name}`", f"{t:.6g}", f"{e:.6g}", f"{s:.2g}", _percent(e, t)]))
    L += ["", "## Full parameters (the robot file)", "",
          "Only the base combinations are determined by the data; the rest is the physically consistent set nearest "
          "to the model the controller had (prior). The truth is the plant's links with the payload folded into the "
          "last link.", "", _row(["parameter", "unit", "truth", "prior", "identified", "error"]), _row(["---"] * 6)]
    for name, unit, t, p, e in zip(names, units, ident.truth, ident.prior, ident.identified, strict=True):
        L.append(_row([name, unit, f"{t:.6g}", f"{p:.6g}", f"{e:.6g}", _percent(e, t)]))
    val = ident.validation_error
    rms = np.sqrt(np.mean(ident.validation_samples.tau.reshape(-1, n) ** 2, axis=0))
    L += ["", "## Validation on a separate trajectory", "",
          "Torque averaged over each momentum window, measured (commanded) vs predicted by the identified robot:", "",
          _row(["joint", "RMS torque [N m]", "RMS prediction error [N m]", "relative"]), _row(["---"] * 4)]
    for i in range(n):
        L.append(_row([str(i + 1), f"{rms[i]:.4g}", f"{val[i]:.3g}", f"{100 * val[i] / rms[i]:.2f} %"]))
    th = ident.threshold
    L += ["", "![measured vs predicted torque](validation_torque.png)", "",
          "## Friction compensation", "",
          "The controller's velocity estimate has an RMS noise of "
          f"{', '.join(f'{v:.3g}' for v in ident.velocity_noise)} rad/s (joints 1..{n}) on the validation run; "
          f"the Coulomb term is compensated as c tanh(v̂ / {ident.robot.friction.velocity:.3g} rad/s), "
          f"{NOISE_VELOCITIES:g} times the largest, so it fades out where the sign of v̂ is noise.", "",
          "## Dynamic threshold", "",
          f"The residual the identified robot leaves on the validation run peaks at "
          f"{', '.join(f'{v:.3g}' for v in th.peak_residual)} N m (joints 1..{n}). The bound "
          f"θ_i = θ_0,i + D_i max(0, 1 − |v̂_i|/v_w,i) + a_i |v̂_i| covering it {th.margin:g} times at every sample "
          "with the least mean, with floors θ_0,i of at least "
          f"{', '.join(f'{v:g}' for v in th.theta0)} N m (the torque term of the law is left at 0: it would rise "
          "with the controller's push against an obstacle):", "",
          "```toml", "[controller]", 'robot = "identified.toml"', 'threshold_mode = "dynamic"',
          f"thresholds = {[float(f'{v:.4g}') for v in th.floor]}  # N m",
          f"threshold_stick = {[float(f'{v:.4g}') for v in th.stick]}  # N m",
          f"threshold_stick_velocity = {[float(f'{v:.4g}') for v in th.stick_velocity]}  # rad/s",
          f"threshold_velocity = {[float(f'{v:.4g}') for v in th.a]}  # N m s/rad",
          f"threshold_torque = {[0.0] * n}", "```", "",
          "## Time taken", "", _row(["step", "wall time [s]"]), _row(["---"] * 2)]
    L += [_row([name, f"{seconds:.1f}"]) for name, seconds in ident.timings.items()] + [""]
    return "\n".join(L)


def _names_units(robot) -> tuple[list[str], list[str]]:
    """Names and units of the entries of ``pi`` of ``robot``'s kind."""
    n = robot.n
    if isinstance(robot, SpatialParameters):
        return spatial_pi_names(n), [*SPATIAL_PI_FIELDS.values()] * n + ["N m s/rad"] * n + ["N m"] * n
    return pi_names(n), [u for u in PI_FIELDS.values() for _ in range(n)]


def _plot(ident: Identification, path: Path) -> None:
    n = ident.robot.n
    s = ident.validation_samples
    measured, predicted = s.tau.reshape(-1, n), (s.W @ ident.identified).reshape(-1, n)
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.2 * n), sharex=True, squeeze=False)
    for i, ax in enumerate(axes[:, 0]):
        ax.plot(s.t, measured[:, i], ".", ms=2, color="0.4", label="measured (commanded)")
        ax.plot(s.t, predicted[:, i], "-", lw=1, color="tab:red", label="predicted, identified robot")
        ax.set_ylabel(f"τ{i + 1} [N m]")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("t [s], end of each momentum window (validation trajectory; torque averaged over it)")
    fig.suptitle("Joint torque on the validation trajectory")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_identification(ident: Identification, scenario_name: str, out: Path) -> dict:
    """Write :data:`FILES` into ``out`` (created); return the JSON summary."""
    out.mkdir(parents=True, exist_ok=True)
    names = _names_units(ident.robot)[0]
    summary = {
        "scenario": scenario_name, "condition_number": ident.fit.cond,
        "base": {name: {"truth": float(t), "identified": float(e), "std": float(s)} for name, t, e, s in
                 zip(ident.base.names, ident.base.of(ident.truth), ident.fit.beta, ident.fit.std, strict=True)},
        "full": {name: {"truth": float(t), "identified": float(e)} for name, t, e in
                 zip(names, ident.truth, ident.identified, strict=True)},
        "validation_rms_error": ident.validation_error.tolist(), "velocity_rms_error": ident.samples.dq_error.tolist(),
        "truth_equivalent_links": [vars(link) for link in ident.truth_robot.links],
        "thresholds": ident.threshold.floor.tolist(), "threshold_velocity": ident.threshold.a.tolist(),
        "threshold_torque": [0.0] * ident.robot.n, "threshold_stick": ident.threshold.stick.tolist(),
        "threshold_stick_velocity": ident.threshold.stick_velocity.tolist(),
        "threshold0": ident.threshold.theta0.tolist(), "margin": ident.threshold.margin,
        "velocity_noise": ident.velocity_noise.tolist(), "compensation_velocity": ident.robot.friction.velocity,
        "validation_peak_residual": ident.threshold.peak_residual.tolist(), "timings_s": ident.timings,
    }
    comment = f"Identified by cosim identify from the plant of scenario {scenario_name} (see identify.md)."
    if isinstance(ident.robot, SpatialParameters):
        write_atomic(out / "identified.urdf", spatial_urdf(ident.robot))
        write_atomic(out / "identified.toml", _spatial_toml(ident.robot, comment))
    else:
        write_atomic(out / "identified.toml", robot_toml(ident.robot, comment))
    write_atomic(out / "identify.md", _markdown(ident, scenario_name))
    write_atomic(out / "identify.json", json.dumps(summary, indent=2) + "\n")
    _plot(ident, out / "validation_torque.png")
    return summary
