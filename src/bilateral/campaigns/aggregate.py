"""A campaign's aggregate: one row per run, statistics of the collected values, a CSV.

``campaign.json`` holds ``n_runs``, ``n_ok`` (runs that exited 0, ``degraded`` ones
included; ``status_counts`` tells them apart), ``n_failed`` (failed or refused),
``backend``, ``workers``, ``wall_time_s``, ``interrupted``, the campaign itself,
``rows`` (``id``, ``index``, ``seed``, ``overrides``, ``swept``, ``status``, ``error``,
``collected``) and ``stats`` (``min``, ``median``, ``p95``, ``max``, ``count`` of each
collected key over the runs that have it). A value that a run's summary does not
hold, or that is not a number or a boolean, is recorded as missing (``null``), never
as zero.
"""

from __future__ import annotations

import csv
import json
import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bilateral.campaigns.spec import Campaign, RunPoint
from bilateral.experiments.config import parse_override, toml_document
from bilateral.jsonfile import write_json

__all__ = ["CampaignRun", "campaign_table", "lookup", "row_for", "statistics", "write_aggregate"]


@dataclass
class CampaignRun:
    """The outcome of a campaign: one row per run, and how it went.

    Attributes
    ----------
    campaign : Campaign
        What was run.
    out_dir : Path
        The campaign's folder (one sub-folder per run).
    backend : str
        ``"joblib"`` or ``"dask"``.
    workers : int
        Number of workers that ran it.
    rows : list of dict
        One aggregate row per finished run (:func:`row_for`).
    wall_time_s : float
        Duration of the campaign [s].
    interrupted : bool
        Stopped by Ctrl-C before every run finished.
    """

    campaign: Campaign
    out_dir: Path
    backend: str
    workers: int
    rows: list[dict[str, Any]] = field(default_factory=list)
    wall_time_s: float = 0.0
    interrupted: bool = False


_ABSENT = object()


def _at(summary: dict[str, Any], path: str) -> Any:
    """What a dotted ``path`` of ``summary`` holds (list indices allowed; a key that holds dots
    itself, ``first_0.5s``, is matched whole, the longest such key first), or ``_ABSENT``."""
    node: Any = summary
    rest = path
    while rest:
        if isinstance(node, dict):
            key = max((k for k in node if rest == k or rest.startswith(k + ".")), key=len, default=None)
            if key is None:
                return _ABSENT
        elif isinstance(node, list):
            key = rest.split(".", 1)[0]
            if not (key.lstrip("-").isdigit() and -len(node) <= int(key) < len(node)):
                return _ABSENT
        else:
            return _ABSENT
        node = node[key] if isinstance(node, dict) else node[int(key)]
        rest = rest[len(key) + 1 :]
    return node


def has_path(summary: dict[str, Any], path: str) -> bool:
    """Whether ``summary`` has the dotted ``path`` at all (whatever it holds there: ``null`` too)."""
    return _at(summary, path) is not _ABSENT


def lookup(summary: dict[str, Any], path: str) -> float | bool | None:
    """The value at a dotted ``path`` of ``summary`` (list indices allowed), if it is a finite number
    or a boolean; ``None`` otherwise. A key that holds dots itself (``first_0.5s``) is matched whole,
    the longest such key first."""
    node = _at(summary, path)
    if isinstance(node, bool):
        return node
    if isinstance(node, (int, float)) and math.isfinite(node):
        return node
    return None


def row_for(
    campaign: Campaign, point: RunPoint, result: dict[str, Any] | None, summary_path: Path | None = None
) -> dict[str, Any]:
    """The aggregate row of one run, from a worker's result or from a summary on disk (resume).

    Parameters
    ----------
    campaign : Campaign
        The campaign (its ``collect`` keys).
    point : RunPoint
        The run.
    result : dict, optional
        The worker's result (``summary``, ``exit_code``, ``wall_time_s``); None on resume.
    summary_path : Path, optional
        The run's ``summary.json``, read when ``result`` is None.
    """
    if result is None:
        summary = json.loads(summary_path.read_text()) if summary_path else {}
        exit_code = {"failed": 1, "refused": 2}.get(summary.get("status", ""), 0)
        wall = None
    else:
        summary, exit_code, wall = result["summary"], result["exit_code"], result["wall_time_s"]
    return {
        "id": point.id,
        "index": point.index,
        "seed": point.seed,
        "overrides": list(point.overrides),
        "swept": point.swept,
        "status": summary.get("status", "failed"),
        "exit_code": exit_code,
        "error": summary.get("error"),
        "collected": {k: lookup(summary, k) for k in campaign.collect},
        "wall_time_s": wall,
        "resumed": result is None,
    }


def statistics(rows: list[dict[str, Any]], keys: tuple[str, ...]) -> dict[str, dict[str, float | int | None]]:
    """``min, median, p95, max, count`` of each of the collected ``keys`` over the ``rows`` that have it
    (booleans as 0/1)."""
    out: dict[str, dict[str, float | int | None]] = {}
    for key in keys:
        values = np.array([float(r["collected"][key]) for r in rows if r["collected"].get(key) is not None])
        if values.size == 0:
            out[key] = {"min": None, "median": None, "p95": None, "max": None, "count": 0}
            continue
        out[key] = {
            "min": float(values.min()),
            "median": float(np.median(values)),
            "p95": float(np.percentile(values, 95)),
            "max": float(values.max()),
            "count": int(values.size),
        }
    return out


def campaign_table(campaign: Campaign) -> dict[str, Any]:
    """The campaign as the tables of a campaign file (``campaign.toml`` reruns or resumes it)."""
    table: dict[str, Any] = {
        "campaign": {
            "scenario": campaign.scenario,
            "seeds": list(campaign.seeds),
            "seed": campaign.campaign_seed,
            "collect": list(campaign.collect),
        }
    }
    if campaign.fixed:
        table["set"] = {".".join(k): v for k, v in map(parse_override, campaign.fixed)}
    for name, entries in (("grid", campaign.grid), ("zip", campaign.zipped)):
        if entries:
            table[name] = dict(entries)
    if campaign.random:
        table["random"] = {"samples": campaign.samples, **campaign.random}
    return table


def write_aggregate(run: CampaignRun) -> dict[str, Any]:
    """Write ``campaign.json``, ``campaign.csv`` and ``campaign.toml`` of ``run`` into its folder; return the aggregate."""
    rows, c = run.rows, run.campaign
    aggregate = {
        "scenario": c.scenario,
        "experiment": c.experiment.name,
        "n_runs": len(c.points()),
        "n_finished": len(rows),
        "n_ok": sum(r["exit_code"] == 0 for r in rows),
        "n_failed": sum(r["exit_code"] != 0 for r in rows),
        "status_counts": dict(Counter(r["status"] for r in rows)),
        "backend": run.backend,
        "workers": run.workers,
        "wall_time_s": run.wall_time_s,
        "interrupted": run.interrupted,
        "collect": list(c.collect),
        "missing_everywhere": [k for k in c.collect if rows and all(r["collected"].get(k) is None for r in rows)],
        "stats": statistics(rows, c.collect),
        "rows": rows,
    }
    write_json(run.out_dir / "campaign.json", aggregate)
    with (run.out_dir / "campaign.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["id", "seed", "status", "error", *c.swept_keys, *c.collect])
        for r in rows:
            w.writerow(
                [
                    r["id"],
                    r["seed"],
                    r["status"],
                    r["error"] or "",
                    *(r["swept"].get(k) for k in c.swept_keys),
                    *(r["collected"].get(k) for k in c.collect),
                ]
            )
    # [random] entries ({uniform = [a, b]}) come out as sub-tables, which read back the same
    (run.out_dir / "campaign.toml").write_text(toml_document(campaign_table(c)))
    return aggregate
