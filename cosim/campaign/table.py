"""The results of a campaign on disk: one CSV row per run, one JSON line per run's summary.

``runs.csv`` (stdlib :mod:`csv`) has the run id, case, status (``ok`` or ``failed``), error
message, the run's parameters (JSON-encoded) and its :data:`~cosim.campaign.worker.RESULT_FIELDS`;
``summaries.jsonl`` holds each finished run's full summary. Both are appended and flushed
run by run, so an interrupted campaign loses at most the run being written: on resume, a
torn last line is dropped, the files are rewritten atomically with the complete rows, and
those runs are skipped.
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

from ..validation import short
from .worker import RESULT_FIELDS

__all__ = ["SUMMARIES", "TABLE", "ResultsTable", "TableError", "columns_for", "foreign_rows", "read_rows"]

TABLE = "runs.csv"
SUMMARIES = "summaries.jsonl"
_HEAD = ("run_id", "case", "status", "error")
_INTS = ("true_link", "isolated_link", "false_alarms")


class TableError(ValueError):
    """The output folder holds a table this campaign cannot continue."""


def foreign_rows(path: Path, rows: dict | list, run_ids: set[str]) -> None:
    """Raise :class:`TableError` if the table at ``path`` holds rows whose run id is not in ``run_ids``."""
    stale = {r["run_id"] for r in (rows.values() if isinstance(rows, dict) else rows)} - set(run_ids)
    if stale:
        raise TableError(f"{path} holds {len(stale)} runs that are not runs of this campaign (its scenario, robot "
                         "file or builds changed since): start it in another --out")


def columns_for(param_keys) -> list[str]:
    """The table's header for a campaign whose runs carry ``param_keys``."""
    return [*_HEAD, *param_keys, *RESULT_FIELDS]


def _complete_lines(path: Path) -> list[str]:
    text = path.read_text() if path.exists() else ""
    lines = text.split("\n")
    return lines[:-1]  # the last piece is "" after a final newline, or a torn line


def _decode(row: dict, params: list[str]) -> dict:
    out = dict(row)
    for k in params:
        out[k] = json.loads(row[k])
    for k in RESULT_FIELDS:
        v = row[k]
        out[k] = None if v == "" else (int(v) if k in _INTS else float(v))
    return out


def read_rows(path: Path) -> list[dict]:
    """The complete rows of a ``runs.csv``, typed (parameters decoded, numbers as numbers, ``None`` for empty).

    A torn last line (the campaign was killed while writing it) is dropped; any other line
    that is not a row of the table raises :class:`TableError` naming the file and the line.
    """
    path = Path(path)
    try:
        lines = _complete_lines(path)
    except UnicodeDecodeError as exc:
        raise TableError(f"{path}: not UTF-8 text (byte {exc.start}): not a table written by cosim campaign") from None
    if not lines:
        return []
    reader = csv.DictReader(lines)
    missing = [c for c in (*_HEAD, *RESULT_FIELDS) if c not in (reader.fieldnames or [])]
    if missing:
        raise TableError(f"{path}: the header lacks {', '.join(missing)}: not a table written by cosim campaign")
    params = [c for c in reader.fieldnames if c not in _HEAD and c not in RESULT_FIELDS]
    rows = []
    for r in reader:
        try:
            if None in r.values() or None in r:
                raise ValueError(f"{len(next(csv.reader([lines[reader.line_num - 1]])))} fields, "
                                 f"the header has {len(reader.fieldnames)}")
            rows.append(_decode(r, params))
        except ValueError as exc:  # json.JSONDecodeError and bad numbers too
            raise TableError(f"{path}: line {reader.line_num} is not a row of this table ({short(str(exc))}): "
                             "repair or delete it, or start the campaign in another --out") from None
    return rows


def _rewrite(path: Path, lines: list[str]) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text("".join(f"{line}\n" for line in lines))
    os.replace(tmp, path)


class ResultsTable:
    """Append-only ``runs.csv`` and ``summaries.jsonl`` in ``out``.

    Parameters
    ----------
    out : Path
        The campaign's output folder (created).
    param_keys : list of str
        Parameter columns, in order.
    """

    def __init__(self, out: Path, param_keys: list[str]):
        self.out = Path(out)
        self.param_keys = list(param_keys)
        self.columns = columns_for(self.param_keys)
        self._csv = self._jsonl = self._writer = None

    @property
    def path(self) -> Path:
        return self.out / TABLE

    def open(self, resume: bool) -> dict[str, dict]:
        """Open for appending; returns the rows already there by run id (empty unless ``resume``).

        Raises
        ------
        TableError
            A table exists and ``resume`` is false, or it has another header.
        """
        self.out.mkdir(parents=True, exist_ok=True)
        lines = _complete_lines(self.path)
        if lines and not resume:
            raise TableError(f"{self.path} exists: pass --resume to continue that campaign, or another --out")
        if lines and next(csv.reader(lines[:1])) != self.columns:
            raise TableError(f"{self.path} was written by a campaign with other parameters; use another --out")
        rows = read_rows(self.path) if lines else []
        done = {r["run_id"]: r for r in rows}
        _rewrite(self.path, lines or [",".join(self.columns)])
        seen, summaries = set(), []
        for line in _complete_lines(self.out / SUMMARIES) if resume else []:
            rid = json.loads(line)["run_id"]
            if rid in done and rid not in seen:
                seen.add(rid)
                summaries.append(line)
        _rewrite(self.out / SUMMARIES, summaries)
        self._csv = self.path.open("a", newline="")
        self._jsonl = (self.out / SUMMARIES).open("a")
        self._writer = csv.DictWriter(self._csv, self.columns, lineterminator="\n")
        return done

    def append(self, row: dict, summary: dict | None = None) -> None:
        """Write one run: its summary line first, then its row (the row marks the run as done)."""
        if summary is not None:
            self._jsonl.write(json.dumps({"run_id": row["run_id"], "summary": summary}, default=float) + "\n")
            self._jsonl.flush()
        cells = {k: "" if row.get(k) is None else str(row[k]).replace("\n", " ") for k in self.columns}
        cells.update({k: json.dumps(row[k]) for k in self.param_keys})
        self._writer.writerow(cells)
        self._csv.flush()

    def close(self) -> None:
        for fh in (self._csv, self._jsonl):
            if fh is not None:
                fh.close()
        self._csv = self._jsonl = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
