"""Campaign statistics from the results rows: pure numpy, no I/O.

Runs are classed by the plant's truth, not by their case: a *contact run* touched an
obstacle (``true_link`` 1 or 2), a *free run* never did. At the threshold the runs used,
a contact run is *detected* if the supervisor switched at or after the first contact,
*early* if it alarmed before it, *missed* otherwise; a free run is a *false alarm* if it
alarmed at all. The offline sweep judges any threshold θ from the residual peaks of
:mod:`~cosim.campaign.worker`: detection rate = share of contact runs with
``r_peak_contact > θ``, false-alarm rate = share of free runs with ``r_peak_free > θ``;
both fall monotonically with θ, which makes the ROC curve. Isolation is the confusion of
the true link against the link the controller isolated (eq. 8), 0 meaning none.
"""

from __future__ import annotations

import json

import numpy as np

__all__ = ["TABLE_FACTORS", "analyze", "breakdown", "confusion", "cross_table", "delays", "label", "link_classes",
           "operating_point", "roc", "thresholds"]

#: Thresholds of the report's ROC table, as multiples of the operating threshold.
TABLE_FACTORS = (0.5, 0.75, 1.0, 1.5, 2.0, 5.0, 10.0)
def thresholds(spec: dict) -> np.ndarray:
    """The geometric threshold grid (N m) of a campaign's ``analysis.thresholds``."""
    return np.geomspace(spec["min"], spec["max"], spec["count"])


def _ok(rows):
    return [r for r in rows if r["status"] == "ok"]


def _contact(rows):
    return [r for r in _ok(rows) if r["true_link"]]


def _free(rows):
    return [r for r in _ok(rows) if not r["true_link"]]


def _rate(hits: int, n: int):
    return hits / n if n else None


def roc(rows, theta: np.ndarray) -> dict:
    """Detection and false-alarm rates at each threshold ``theta`` (N m) from the residual peaks.

    Returns
    -------
    dict
        ``threshold``, ``detection_rate``, ``false_alarm_rate`` (lists, NaN where a class is
        empty), ``contact_runs``, ``free_runs``.
    """
    peak_c = np.array([r["r_peak_contact"] for r in _contact(rows)], float)
    peak_f = np.array([r["r_peak_free"] for r in _free(rows)], float)

    def share(peaks):
        if not peaks.size:
            return np.full(theta.shape, np.nan)
        return np.mean(peaks[None, :] > theta[:, None], axis=1)

    return {"threshold": theta.tolist(), "detection_rate": share(peak_c).tolist(),
            "false_alarm_rate": share(peak_f).tolist(), "contact_runs": int(peak_c.size), "free_runs": int(peak_f.size)}


def operating_point(rows) -> dict:
    """What the runs did at their own threshold: detected, early, missed, false alarms (counts and rates)."""
    contact, free = _contact(rows), _free(rows)
    detected = sum(r["t_detect"] is not None and r["t_detect"] >= r["t_first_contact"] for r in contact)
    early = sum(r["t_detect"] is not None and r["t_detect"] < r["t_first_contact"] for r in contact)
    alarms = sum(r["t_detect"] is not None for r in free)
    return {"contact_runs": len(contact), "free_runs": len(free), "detected": detected, "early_alarm": early,
            "missed": len(contact) - detected - early, "false_alarms": alarms,
            "detection_rate": _rate(detected, len(contact)), "early_alarm_rate": _rate(early, len(contact)),
            "false_alarm_rate": _rate(alarms, len(free))}


def link_classes(rows, n_links: int | None = None) -> tuple[int, ...]:
    """Row/column labels of the confusion table: 0 (no contact, no alarm), then the links 1 to n.

    ``n_links`` is the robot's joint count; a finished run struck on or isolating a higher link
    (or no ``n_links``) extends the labels to that link.
    """
    seen = [max(r["true_link"], r["isolated_link"]) for r in _ok(rows)]
    return tuple(range(max([n_links or 0, *seen]) + 1))


def delays(rows, n_links: int | None = None) -> dict:
    """Detection delays (s) of the contact runs detected after the contact, by true link (``"1"``, ``"2"``, …)."""
    out = {}
    for link in link_classes(rows, n_links)[1:]:
        d = [r["detection_delay"] for r in _contact(rows) if r["true_link"] == link
             and r["detection_delay"] is not None and r["detection_delay"] >= 0]
        out[str(link)] = sorted(d)
    return out


def _stats(values) -> dict:
    v = np.asarray(values, float)
    if not v.size:
        return {"n": 0, "median": None, "p90": None, "max": None}
    return {"n": int(v.size), "median": float(np.median(v)), "p90": float(np.percentile(v, 90)),
            "max": float(v.max())}


def _judged(rows):
    """Runs whose isolation means something: free runs and contact runs not alarmed before the contact."""
    return [r for r in _ok(rows) if not r["true_link"] or r["t_detect"] is None
            or r["t_detect"] >= r["t_first_contact"]]


def confusion(rows, n_links: int | None = None) -> list[list[int]]:
    """Counts ``[true link][isolated link]``, links :func:`link_classes`, over the free runs and the contact
    runs that did not alarm before the contact (their isolated link would be the false alarm's)."""
    n = len(link_classes(rows, n_links))
    table = np.zeros((n, n), int)
    for r in _judged(rows):
        table[r["true_link"], r["isolated_link"]] += 1
    return table.tolist()


def _isolation_accuracy(rows):
    """Share of the contact runs detected after contact whose isolated link is the true one."""
    det = [r for r in _contact(rows) if r["t_detect"] is not None and r["t_detect"] >= r["t_first_contact"]]
    return _rate(sum(r["isolated_link"] == r["true_link"] for r in det), len(det))


def _level(value) -> str:
    return json.dumps(value) if isinstance(value, list | dict) else str(value)


def label(level: str) -> str:
    """A level for display: numbers to 4 significant digits (``[0.0003835, 0.000767]``)."""
    try:
        value = json.loads(level)
    except ValueError:
        return level
    if isinstance(value, list) and all(isinstance(v, int | float) for v in value):
        return "[" + ", ".join(f"{v:.4g}" for v in value) + "]"
    return f"{value:.4g}" if isinstance(value, float) else level


def breakdown(rows, key: str, theta: float) -> list[dict]:
    """Per level of parameter ``key``: runs, operating point, noise floor, offline rates at ``theta``.

    The noise floor is the distribution of ``r_peak_free`` over the free runs (N m).
    """
    levels = sorted({_level(r[key]) for r in _ok(rows)}, key=_order)
    out = []
    for level in levels:
        sub = [r for r in rows if _level(r[key]) == level]
        sweep = roc(sub, np.array([theta]))
        out.append({"level": level, "label": label(level), "runs": len(_ok(sub)), **operating_point(sub),
                    "noise_floor": _stats([r["r_peak_free"] for r in _free(sub)]),
                    "delay": _stats([d for ds in delays(sub).values() for d in ds]),
                    "offline_detection_rate": sweep["detection_rate"][0],
                    "offline_false_alarm_rate": sweep["false_alarm_rate"][0]})
    return out


def _order(level: str):
    """Numbers and lists of numbers by value, before the other levels in text order."""
    try:
        value = json.loads(level)
    except ValueError:
        return (1, (), level)
    numbers = value if isinstance(value, list) else [value]
    if all(isinstance(v, int | float) for v in numbers):
        return (0, tuple(numbers), "")
    return (1, (), level)


def cross_table(rows, key_a: str, key_b: str) -> dict:
    """Operating point and noise floor (median ``r_peak_free`` of the free runs, N m) per pair of levels.

    Returns
    -------
    dict
        ``keys``, ``rows`` and ``cols`` (the levels of ``key_a`` and ``key_b``), and
        ``false_alarm_rate``, ``detection_rate``, ``free_runs``, ``noise_floor`` as
        ``[row][col]`` lists (``None`` where a cell has no run of the class).
    """
    ok = _ok(rows)
    la = sorted({_level(r[key_a]) for r in ok}, key=_order)
    lb = sorted({_level(r[key_b]) for r in ok}, key=_order)
    cells = [[[r for r in ok if _level(r[key_a]) == a and _level(r[key_b]) == b] for b in lb] for a in la]

    def each(f):
        return [[f(c) for c in line] for line in cells]

    return {"keys": [key_a, key_b], "rows": [label(a) for a in la], "cols": [label(b) for b in lb],
            "false_alarm_rate": each(lambda c: operating_point(c)["false_alarm_rate"]),
            "detection_rate": each(lambda c: operating_point(c)["detection_rate"]),
            "free_runs": each(lambda c: len(_free(c))),
            "noise_floor": each(lambda c: _stats([r["r_peak_free"] for r in _free(c)])["median"])}


def _at_reference(rows, reference: dict, free_key: str):
    """The rows whose reference parameters other than ``free_key`` have their reference values."""
    fixed = {k: _level(v) for k, v in reference.items() if k != free_key}
    return [r for r in rows if all(_level(r[k]) == v for k, v in fixed.items())]


def analyze(rows, theta: np.ndarray, operating_threshold: float, group: str | None, params: list[str],
            window: float, reference: dict | None = None, n_links: int | None = None) -> dict:
    """Every statistic of a campaign, JSON-ready.

    Parameters
    ----------
    rows : list of dict
        The campaign's rows (:func:`~cosim.campaign.table.read_rows` or the driver's).
    theta : array
        Threshold sweep, N m (``operating_threshold`` is added to it).
    operating_threshold : float
        The threshold the runs used (the paper's 0.02 N m), N m: the breakdowns report the
        offline rates there.
    group : str or None
        Parameter with one ROC curve per level (e.g. ``mismatch``).
    params : list of str
        Discrete parameters to break the results down by (those with more than one level
        are); the first two also get a :func:`cross_table`.
    window : float
        The contact window of ``r_peak_contact``, s (recorded with the statistics).
    reference : dict, optional
        Parameter -> reference value (the base scenario's, e.g. mismatch 0 and K 50): each
        breakdown holds the other reference parameters there, one at a time around the base.
    n_links : int, optional
        The robot's joint count: the links of the placement, delay and confusion tables
        (:func:`link_classes`; ``links`` in the result).
    """
    reference = {k: v for k, v in (reference or {}).items() if any(_level(r[k]) == _level(v) for r in _ok(rows))}
    ok = _ok(rows)
    theta = np.union1d(theta, [operating_threshold])
    cases = sorted({r["case"] for r in rows})
    links = link_classes(rows, n_links)
    placement = {c: {str(k): sum(r["case"] == c and r["true_link"] == k for r in ok) for k in links} for c in cases}
    by = {k: breakdown(_at_reference(rows, reference, k), k, operating_threshold) for k in params
          if len({_level(r[k]) for r in ok}) > 1}
    roc_groups = {}
    if group is not None:
        for level in (b["level"] for b in by.get(group, [])):
            roc_groups[level] = roc([r for r in rows if _level(r[group]) == level], theta)
    d = delays(rows, n_links)
    return {
        "runs": len(rows), "finished": len(ok), "failed": [{"run_id": r["run_id"], "case": r["case"],
                                                           "error": r["error"]} for r in rows if r["status"] != "ok"],
        "links": list(links), "placement": placement, "operating_threshold": operating_threshold,
        "contact_window": window,
        "roc_table": roc(rows, operating_threshold * np.array(TABLE_FACTORS)),
        "operating_point": operating_point(rows), "roc": roc(rows, theta), "roc_group": group,
        "roc_by_group": roc_groups, "delays": d,
        "delay_stats": {link: _stats(v) for link, v in d.items()} | {"all": _stats([x for v in d.values() for x in v])},
        "confusion": confusion(rows, n_links), "isolation_accuracy": _isolation_accuracy(rows), "breakdown": by,
        "reference": {k: label(_level(v)) for k, v in reference.items()},
        "cross": cross_table(rows, *list(by)[:2]) if len(by) >= 2 else None,
    }
