#!/usr/bin/env python3
"""Summarise the runs of ``scripts/reproduce_real_balls.sh``: results.json and learning curves.

Reads the run folder (metrics.jsonl of every training, the evaluate and oracle JSON) and writes
``OUT_DIR/results.json`` (every fresh-episode success rate with its 95% Wilson interval and
outcome counts, the oracles, the per-seed and pooled finals) and
``OUT_DIR/real_balls_learning_curves.png`` (training success against episodes, one panel per
launcher, the oracle dashed, the fresh-episode finals as error bars).

Usage: ``python scripts/summarize_real_balls.py OUT_DIR [--figure PATH]``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tabletennis.base.files import atomic_write_text  # noqa: E402
from tabletennis.base.limits import strict_json  # noqa: E402
from tabletennis.io.plots import curve_panels  # noqa: E402
from tabletennis.runs.evaluation import wilson_interval  # noqa: E402

#: (panel, label, run-name prefix, launcher of the fresh evaluation)
RUNS = (
    ("rally", "plain REPS", "rally-plain", "rally"),
    ("rally", "remedy", "rally-remedy", "rally"),
    ("rally", "plain REPS from distance", "rally-distance", "rally"),
    ("default", "plain REPS", "default-plain", "default"),
)


def _read(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _curve(folder: Path) -> np.ndarray | None:
    try:
        rows = [json.loads(line) for line in (folder / "metrics.jsonl").read_text().splitlines()]
    except OSError:
        return None
    return np.array([r["success_rate"] for r in rows if "success_rate" in r])


def summarize(out: Path) -> dict:
    """The results of the run folder ``out`` (see the module docstring)."""
    results: dict = {"oracle": {}, "starts": {}, "runs": {}, "cross": {}}
    for launcher in ("rally", "default"):
        oracle = _read(out / f"oracle-{launcher}.json")
        if oracle:
            results["oracle"][launcher] = {
                k: oracle.get(k) for k in ("episodes", "primitives", "success_rate", "failures")
            }
    for name in ("start-uniform-rally", "start-distance-rally"):
        if doc := _read(out / f"{name}.json"):
            results["starts"][name] = _evaluation(doc)
    for name in ("cross-rally-on-default", "cross-default-on-rally"):
        if doc := _read(out / f"{name}.json"):
            results["cross"][name] = _evaluation(doc)
    panels: dict[str, dict[str, np.ndarray]] = {}
    finals: dict[str, dict[str, tuple[float, float, float]]] = {}
    for panel, label, prefix, _ in RUNS:
        seeds, curves = {}, []
        for folder in sorted(out.glob(f"{prefix}-[0-9]*")):
            if not folder.is_dir():
                continue
            curve = _curve(folder)
            entry = {"curve": None if curve is None else curve.tolist()}
            for kind in ("eval", "greedy"):
                if doc := _read(out / f"{folder.name}-{kind}.json"):
                    entry[kind] = _evaluation(doc)
            seeds[folder.name.rsplit("-", 1)[1]] = entry
            if curve is not None and curve.size:
                curves.append(curve)
        if not seeds:
            continue
        pooled = _pool([s["eval"] for s in seeds.values() if "eval" in s])
        results["runs"][f"{panel}/{label}"] = {"seeds": seeds, "pooled_eval": pooled}
        if curves:
            length = min(len(c) for c in curves)
            panels.setdefault(panel, {})[label] = np.array([c[:length] for c in curves])
            if pooled:
                finals.setdefault(panel, {})[label] = (pooled["success_rate"], *pooled["ci95"])
    results["_panels"], results["_finals"] = panels, finals
    return results


def _evaluation(doc: dict) -> dict:
    n = int(doc.get("episodes", 0))
    rate = float(doc.get("success_rate", 0.0))
    return {
        "episodes": n,
        "success_rate": rate,
        "ci95": list(wilson_interval(round(rate * n), n)),
        "outcomes": {k: v for k, v in doc.get("outcomes", {}).items() if v},
    }


def _pool(evaluations: list[dict]) -> dict | None:
    if not evaluations:
        return None
    n = sum(e["episodes"] for e in evaluations)
    k = sum(round(e["success_rate"] * e["episodes"]) for e in evaluations)
    return {"episodes": n, "success_rate": k / n, "ci95": list(wilson_interval(k, n))}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="the folder of reproduce_real_balls.sh")
    parser.add_argument("--figure", type=Path, help="figure path (default OUT/...png)")
    args = parser.parse_args(argv)
    results = summarize(args.out)
    panels, finals = results.pop("_panels"), results.pop("_finals")
    if panels:
        ceilings = {k: v["success_rate"] for k, v in results["oracle"].items()}
        curve_panels(panels, args.figure or args.out / "real_balls_learning_curves.png",
                     ceilings=ceilings, finals=finals, episodes_per_iteration=200,
                     title="REPS on the gating (bars: fresh-episode finals; "
                           "dashed: oracle)")  # fmt: skip
    atomic_write_text(args.out / "results.json", strict_json(results, indent=1))
    print(strict_json(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
