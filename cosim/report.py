"""``report.md``: the quantitative statements of the paper's Sect. V beside one run's values.

:data:`PAPER` holds each claim of Sect. V once, with where it is stated; :func:`rows`
pairs them with a run's summary and says whether the run agrees; :func:`render` writes
the Markdown. Pure text building, no file I/O.
"""

from __future__ import annotations

__all__ = ["PAPER", "render", "rows"]

#: Sect. V's numbers: (key, statement, paper value, where in the paper).
PAPER = (
    ("t_detect", "collision detected (threshold 0.02 N m)", 0.795, "Sect. V, Fig. 3: t_c = 0.795 s"),
    ("t_switch", "switch to the hybrid law", 4.133, "Sect. V, Fig. 3: t_sw = 4.133 s"),
    ("f_mean", "mean of f = ||r|| in the hybrid phase", 0.1, "Sect. V, Fig. 5: f_d = 0.1 N m"),
    ("angle", "contact excursion on the contour", 19.0, "Sect. V, Fig. 8: about 2 pi rho 19/360 m"),
    ("p2p", "normal-force peak-to-peak / mean", 0.40, "Sect. V, Fig. 7: less than 40 %"),
)


def _fmt(v, unit="", digits=3):
    if v is None:
        return "—"
    return f"{v:.{digits}f}{unit}"


def rows(summary: dict) -> list[tuple[str, str, str, str]]:
    """Table rows (statement, paper, this run, note)."""
    h = summary.get("hybrid") or {}
    out = []
    for key, text, paper, where in PAPER:
        if key == "t_detect":
            v = summary.get("t_detect")
            note = (f"first contact at {_fmt(summary.get('t_first_contact'))} s, delay "
                    f"{_fmt(summary.get('detection_delay'), ' s')}")
            out.append((text, f"{paper} s ({where})", _fmt(v, " s"), note))
        elif key == "t_switch":
            v = summary.get("t_switch")
            note = ("depends on the post-impact transient, i.e. on the computed-torque gains and the velocity "
                    "estimator, which the paper does not give") if v is not None else "no switch"
            out.append((text, f"{paper} s ({where})", _fmt(v, " s"), note))
        elif key == "f_mean":
            v = h.get("f_mean")
            note = f"rms error {_fmt(h.get('f_rms_error'), ' N m', 4)}" if h else "no hybrid phase"
            out.append((text, f"{paper} N m ({where})", _fmt(v, " N m", 4), note))
        elif key == "angle":
            v = h.get("contact_angle_excursion_deg")
            out.append((text, f"≈ {paper:g}° ({where})", _fmt(v, "°", 1),
                        f"contact lost {_fmt(100 * h['contact_lost_fraction'], ' %', 1)} of the time" if h else ""))
        elif key == "p2p":
            v = h.get("normal_force_peak_to_peak_ratio")
            ok = "agrees" if v is not None and v < paper else "does not agree"
            out.append((text, f"< {100 * paper:.0f} % ({where})", _fmt(None if v is None else 100 * v, " %", 1),
                        f"{ok}; mean normal force {_fmt(h.get('normal_force_mean'), ' N')}" if h else ""))
    jump = summary.get("torque_jump")
    if jump:
        out.append(("smooth torques across the phases", "Fig. 9: transitions 'in a rather smooth way'",
                    f"largest step change {_fmt(jump.get('max'), ' N m', 4)}",
                    f"at detection {_fmt(jump.get('at_detect'), ' N m', 4)}, at switch "
                    f"{_fmt(jump.get('at_switch'), ' N m', 4)}"))
    return out


def _mm(v):
    return None if v is None else 1e3 * v


def _reaction_lines(m: dict | None) -> list[str]:
    """The ``## Reaction`` section: what the reaction did to the contact (cosim.reaction_measures)."""
    if not m:
        return []
    release = f", released at {_fmt(m['t_release'], ' s')}" if m.get("t_release") is not None else ", not released"
    return ["", "## Reaction", "",
            f"Strategy `{m['strategy']}` (after release: {m['after_release']}); detected at "
            f"{_fmt(m['t_detect'], ' s')}, reaction from {_fmt(m['t_react'], ' s')}{release}.", "",
            "| measure | value |", "|---|---|",
            f"| impact speed (clearance closing rate before the first contact) | {_fmt(m['impact_speed'], ' m/s')} |",
            f"| contact force at detection | {_fmt(m['force_at_detection'], ' N')} |",
            f"| peak contact force | {_fmt(m['peak_force'], ' N')} |",
            f"| peak contact force from the detection on | {_fmt(m['peak_force_after_detection'], ' N')} |",
            f"| time in contact after detection | {_fmt(m['contact_time_after_detection'], ' s')} |",
            f"| contact impulse | {_fmt(m['impulse'], ' N s', 4)} |",
            f"| largest penetration | {_fmt(_mm(m['max_penetration']), ' mm', 2)} |",
            f"| moved away from the obstacle (clearance at end - at detection) | "
            f"{_fmt(_mm(m['moved_away']), ' mm', 1)} |",
            f"| time to rest (speed < {m['rest_speed']:g} rad/s to the end) | {_fmt(m['time_to_rest'], ' s')} |"]


def render(summary: dict, scenario_name: str, figures: list[str], notes: list[str] | None = None) -> str:
    """The Markdown report of a run."""
    lines = [f"# Run report: `{scenario_name}`", "",
             "Each quantitative statement of Sect. V of De Luca & Mattone beside this run's value.", ""]
    status = summary.get("status", "ok")
    if status != "ok":
        at = f" at t = {summary['time']:.4f} s" if isinstance(summary.get("time"), float) else ""
        lines += [f"**This run did not finish: {status}{at} ({summary.get('error', 'no error recorded')}). "
                  f"The values and figures cover the {summary.get('simulated_time_s', 0):.3f} s its log holds.**", ""]
    lines += ["| statement | paper | this run | note |", "|---|---|---|---|"]
    lines += [f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows(summary)]
    ce = summary.get("contact_estimate") or {}
    lines += ["", "## Detection and identification", "",
              f"- false alarms (threshold crossings without contact): {summary.get('false_alarms')}",
              f"- largest |r_i| in free motion: {_fmt(summary.get('free_motion_residual_max'), ' N m', 4)}",
              f"- isolated link (eq. 8): {summary.get('isolated_link')} (true: {summary.get('true_link')})"]
    if ce.get("samples"):
        distance = (f"distance {_fmt(ce['distance_estimated'], ' m')} vs true {_fmt(ce['distance_true'], ' m')}, "
                    if "distance_true" in ce else "at the given contact point, ")
        lines.append(f"- contact estimate (Sect. III, quasi-static, {ce['samples']} samples): {distance}normal force "
                     f"{_fmt(ce['force_estimated'], ' N')} vs true {_fmt(ce['force_true'], ' N')}")
    ch = summary.get("contact_estimate_hybrid")
    if ch:
        distance = (f"of the distance {_fmt(100 * ch['distance_rel_error'], ' %', 1)} per sample, "
                    f"{_fmt(100 * ch['distance_rel_error_averaged'], ' %', 1)} after a {ch['average_s'] * 1e3:.0f} ms "
                    "moving mean; " if "distance_rel_error" in ch else f"({ch['average_s'] * 1e3:.0f} ms moving mean) ")
        lines.append(f"- contact estimate over the hybrid phase ({ch['samples']} samples, normal force "
                     f"{_fmt(ch['force_true'], ' N')}): median relative error {distance}"
                     f"of the normal force {_fmt(100 * ch['force_rel_error'], ' %', 1)}, "
                     f"{_fmt(100 * ch['force_rel_error_averaged'], ' %', 1)}")
    h = summary.get("hybrid")
    if h:
        lines += ["", "## Hybrid phase", "", f"Judged from {h['window'][0]:.2f} s to {h['window'][1]:.2f} s.", "",
                  f"- f: mean {_fmt(h['f_mean'], ' N m', 4)}, rms error {_fmt(h['f_rms_error'], ' N m', 4)}",
                  f"- s: rms error against s_d {_fmt(h['s_rms_error'], ' rad/s', 4)}",
                  f"- normal force: mean {_fmt(h['normal_force_mean'], ' N')}, peak-to-peak "
                  f"{_fmt(100 * (h['normal_force_peak_to_peak_ratio'] or 0), ' %', 1)} of the mean"]
    lines += _reaction_lines(summary.get("reaction"))
    if notes:
        lines += ["", "## Notes", ""] + [f"- {n}" for n in notes]
    rt = summary.get("realtime_factor")
    lines += ["", "## Figures", ""] + [f"![{f}](figures/{f})" for f in figures]
    if rt:
        lines += ["", f"Simulated {summary['simulated_time_s']:.1f} s in {summary['wall_time_s']:.2f} s "
                      f"({rt:.0f}× real time)."]
    return "\n".join(lines) + "\n"
