"""``campaign.md``: the campaign's statistics and figures as a Markdown report.

Text only: every number comes from :func:`~cosim.campaign.analysis.analyze` (and, with a
group, :func:`~cosim.campaign.scorecard.scorecard` against the campaign's targets) and the
invocation's :class:`~cosim.campaign.driver.CampaignRun` figures passed in ``speed``; the
figures are the PNGs of :mod:`~cosim.campaign.plots`, referenced by relative path.
"""

from __future__ import annotations

from pathlib import Path

from .scorecard import TARGET_KEYS, meets

__all__ = ["campaign_markdown"]



def _name(link: int) -> str:
    return f"link {link}" if link else "none"


def _pct(x) -> str:
    return "—" if x is None or x != x else f"{100 * x:.1f} %"


def _ms(x) -> str:
    return "—" if x is None else f"{1e3 * x:.0f} ms"


def _floor(x) -> str:
    return "—" if x is None else f"{x:.4f}"


def _table(header: list[str], rows: list[list]) -> list[str]:
    return [f"| {' | '.join(header)} |", f"|{'---|' * len(header)}", *(f"| {' | '.join(map(str, r))} |" for r in rows)]


def _headline(s: dict) -> list[str]:
    op, theta, d = s["operating_point"], s["operating_threshold"], s["delay_stats"]
    return [
        f"## At the runs' threshold θ = {theta:g} N·m", "",
        f"- **Detection rate** {_pct(op['detection_rate'])}: {op['detected']} of {op['contact_runs']} runs that "
        f"touched an obstacle were detected at or after the contact; {op['early_alarm']} alarmed before it "
        f"({_pct(op['early_alarm_rate'])}), {op['missed']} were missed.",
        f"- **False-alarm rate** {_pct(op['false_alarm_rate'])}: {op['false_alarms']} of {op['free_runs']} runs "
        f"without contact alarmed.",
        f"- **Detection delay** median {_ms(d['all']['median'])}, 90th percentile {_ms(d['all']['p90'])}, "
        f"max {_ms(d['all']['max'])} ("
        + ", ".join(f"link {k}: median {_ms(v['median'])}" for k, v in d.items() if k != "all") + ").",
        f"- **Isolation accuracy** {_pct(s['isolation_accuracy'])} of the detected contacts (eq. 8).", "",
    ]


def _scorecard(card: dict) -> list[str]:
    """Each level of the group side by side, and the targets' line with what each level misses in bold."""
    t, window = card["targets"], card["window"]
    fmt = {"false_alarm_rate": _pct, "detection_rate": _pct, "isolation": _pct, "median_delay": _ms}

    def cell(line, key, count):
        text = f"{fmt[key](line[key])}{count}"
        return f"**{text}**" if t.get(key) is not None and meets(line[key], t[key], key) is False else text

    body = [[f"`{line['level']}`", cell(line, "false_alarm_rate", f" ({line['false_alarms']}/{line['free_runs']})"),
             cell(line, "detection_rate", f" ({line['detected']}/{line['contact_runs']}, "
                                          f"{line['early_alarms']} early)"),
             cell(line, "isolation", f" ({line['isolated']}/{line['detected']})"), cell(line, "median_delay", ""),
             f"{line['sub_threshold']} ({line['sub_threshold_detected']} detected); "
             f"{_pct(line['collision_detection_rate'])} of the others"]
            for line in card["levels"]]
    if t:
        body.append(["target", *(f"{'≤' if TARGET_KEYS[k] == 'max' else '≥'} {fmt[k](t[k])}" if k in t else "—"
                                 for k in TARGET_KEYS), "—"])
    return [f"## By `{card['group']}`, against the targets", "",
            f"Detected: declared at or after the first contact and within {window * 1e3:g} ms of it; isolation over "
            "those; false alarms over the runs that never touched an obstacle. In bold: short of the target.", "",
            *_table([card["group"], "false alarms", f"detected within {window * 1e3:g} ms", "isolation",
                     "median delay", f"contacts below θ₀ within {window * 1e3:g} ms"], body),
            f"Contacts below θ₀: the plant's true contact torque stayed under the threshold θ₀ on every joint for "
            f"the whole {window * 1e3:g} ms (not a collision by the paper's definition); they remain in the "
            "detection rate, and the rate over the other contacts is given beside them.", ""]


def _roc(s: dict, figures: dict) -> list[str]:
    t = s["roc_table"]
    rows = [[f"{th:.4g}", _pct(dr), _pct(fa)] for th, dr, fa in
            zip(t["threshold"], t["detection_rate"], t["false_alarm_rate"], strict=True)]
    return ["## Threshold sweep (ROC)", "",
            f"From each run's residual peaks, any threshold θ is judged without re-running: a contact run counts "
            f"as detected if max|r| exceeds θ within {1e3 * s['contact_window']:g} ms of its first contact, a run "
            f"without contact as a false alarm if max|r| ever exceeds θ."
            + (f" One curve per level of `{s['roc_group']}`." if s["roc_group"] else ""), "",
            f"![ROC]({figures['roc'].name})", "",
            *_table(["θ [N·m]", "detection rate", "false-alarm rate"], rows), ""]


def _delays(s: dict, figures: dict) -> list[str]:
    rows = [[f"link {k}", v["n"], _ms(v["median"]), _ms(v["p90"]), _ms(v["max"])]
            for k, v in s["delay_stats"].items() if k != "all"]
    return ["## Detection delay", "", f"![detection delay]({figures['delays'].name})", "",
            *_table(["struck", "detected runs", "median", "90th percentile", "max"], rows), ""]


def _isolation(s: dict, figures: dict) -> list[str]:
    rows = [[f"**{_name(t)}**", *row] for t, row in zip(s["links"], s["confusion"], strict=True)]
    return ["## Isolation (" + " vs ".join(_name(k) for k in s["links"][1:]) + ")", "",
            "Rows: the link the plant reports in contact (none: the run never touched an obstacle); columns: "
            "the link the controller isolated (none: no alarm). Contact runs that alarmed before the contact "
            f"({s['operating_point']['early_alarm']}) are left out: their isolated link is the false alarm's.", "",
            *_table(["struck \\ isolated", *map(_name, s["links"])], rows), "",
            f"![isolation]({figures['isolation'].name})", ""]


def _cross(s: dict, figures: dict) -> list[str]:
    c = s["cross"]
    out = [f"## {c['keys'][0]} × {c['keys'][1]}", "",
           f"False-alarm rate of the runs without contact / share of the contact runs detected after the contact, "
           f"at θ = {s['operating_threshold']:g} N·m; noise floor (median free-motion max|r|, N·m) in brackets.", ""]
    body = [[f"`{a}`", *(f"{_pct(fa)} / {_pct(dr)} ({_floor(nf)})" for fa, dr, nf in zip(fas, drs, nfs, strict=True))]
            for a, fas, drs, nfs in zip(c["rows"], c["false_alarm_rate"], c["detection_rate"], c["noise_floor"],
                                        strict=True)]
    return [*out, *_table([f"{c['keys'][0]} \\ {c['keys'][1]}", *(f"`{b}`" for b in c["cols"])], body), "",
            f"![{c['keys'][0]} x {c['keys'][1]}]({figures['cross'].name})", ""]


def _breakdowns(s: dict, figures: dict) -> list[str]:
    out = ["## Effect of the parameters", "",
           "Noise floor: the largest max|r| [N·m] of each run without contact (its whole free motion). Rates at the "
           "runs' threshold. `mismatch` is the controller's masses and inertias off from the plant's, in %."
           + (" One parameter at a time: each table holds the other grid parameters at the base scenario's values ("
              + ", ".join(f"{k} {v}" for k, v in s["reference"].items()) + ")." if s["reference"] else ""), ""]
    for key, rows in s["breakdown"].items():
        body = [[f"`{r['label']}`", r["runs"], r["free_runs"], _floor(r["noise_floor"]["median"]),
                 _floor(r["noise_floor"]["p90"]), _floor(r["noise_floor"]["max"]), _pct(r["false_alarm_rate"]),
                 _pct(r["detection_rate"]), _pct(r["early_alarm_rate"]), _ms(r["delay"]["median"])] for r in rows]
        out += [f"### {key}", "", *_table([key, "runs", "free runs", "floor median", "floor p90", "floor max",
                                           "false alarms", "detected", "early alarm", "median delay"], body), "",
                f"![{key}]({figures['breakdown'][key].name})", ""]
    return out


def campaign_markdown(name: str, description: str, s: dict, speed: dict, figures: dict[str, Path]) -> str:
    """The report text.

    Parameters
    ----------
    s : dict
        :func:`~cosim.campaign.analysis.analyze` output.
    speed : dict
        ``new`` runs of ``stop_time`` s in ``wall_time_s`` s on ``workers`` workers, ``throughput`` runs/s.
    figures : dict
        :func:`~cosim.campaign.plots.write_plots` output (linked by file name).
    """
    placement = [[f"`{case}`", *(p[str(k)] for k in s["links"])] for case, p in s["placement"].items()]
    rate = "—" if speed["throughput"] is None else f"{speed['throughput']:.1f} runs/s"
    lines = [f"# Campaign `{name}`", "", *([description, ""] if description else []),
             f"{s['runs']} runs ({s['finished']} finished, {len(s['failed'])} failed) of {speed['stop_time']:g} s "
             f"each. This invocation ran {speed['new']} of them in {speed['wall_time_s']:.1f} s on "
             f"{speed['workers']} Dask worker(s): **{rate}**.", "",
             "Where the cases' obstacles were actually struck (runs by case and struck link):", "",
             *_table(["case", "no contact", *(_name(k) for k in s["links"][1:])], placement), "",
             *_headline(s), *(_scorecard(s["scorecard"]) if s.get("scorecard") else []), *_roc(s, figures),
             *_delays(s, figures), *_isolation(s, figures)]
    if s["cross"]:
        lines += _cross(s, figures)
    if s["breakdown"]:
        lines += _breakdowns(s, figures)
    if s["failed"]:
        lines += ["## Failed runs", "", *_table(["run", "case", "error"],
                                              [[f"`{f['run_id']}`", f["case"], f["error"]] for f in s["failed"][:20]])]
        if len(s["failed"]) > 20:
            lines.append(f"\n… and {len(s['failed']) - 20} more, see `runs.csv`.")
        lines.append("")
    pngs = [p for p in (figures["roc"], figures["delays"], figures["isolation"], figures["cross"]) if p]
    pngs += figures["breakdown"].values()
    lines += ["Files: `runs.csv` (one row per run), `summaries.jsonl` (each run's summary), `campaign.json` "
              f"(these statistics), figures {', '.join(f'`{p.name}`' for p in pngs)}.", ""]
    return "\n".join(lines)
