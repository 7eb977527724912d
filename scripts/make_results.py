"""The results tables of the docs, written from the results JSON that the studies wrote.

Each table in the docs sits between ``<!-- results:NAME:start -->`` and
``<!-- results:NAME:end -->`` markers and is rendered here from one results file under
``docs/figures/`` (``TABLES``), with the command that made the file and its code version under
it. ``--check`` fails (exit 1) when a table in the docs differs from what this script writes from
the JSON in the repository, so an edited number or a stale table cannot go unnoticed
(``tests/test_results_tables.py`` runs it).

    python scripts/make_results.py            # rewrite every table
    python scripts/make_results.py --check    # exit 1 if a table is stale
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FIGURES = ROOT / "docs" / "figures"
#: Learner labels of the table-tennis study, in the order the tables list them.
LEARNERS = {
    "model": "model-based REPS (default)",
    "plain": "plain REPS (the paper's)",
    "linucb": "LinUCB",
    "thompson": "Thompson sampling",
    "enac": "eNAC",
    "reinforce": "REINFORCE",
    "remedy": "REPS remedy",
}


def _interval(values: list[float]) -> str:
    return f"[{values[0]:.3f}, {values[1]:.3f}]"


def _provenance(doc: dict) -> str:
    """The line under a table: the command and the code version that wrote its results."""
    command = doc.get("command")
    version = doc.get("code_version", "unknown")
    if not command:
        return (
            "Written by `scripts/reproduce_table_tennis.py` (its settings are in the results file)."
        )
    command = re.sub(r"--out \S+", "--out DIR", command)  # where it wrote is the user's choice
    return f"Written by `{command}` at code version `{version}`."


def learners_table(doc: dict, launcher: str) -> str:
    """Every learner of a curves study on one launcher: sampled and greedy finals, early speed."""
    curves = doc["curves"][launcher]
    early = min(3, doc["settings"]["iterations"] - 1)
    episodes = (early + 1) * doc["settings"]["episodes_per_iteration"]
    rows = [
        "| learner | final, sampled: mean [95% t over seeds] | final, greedy | pooled sampled "
        f"[Wilson] | training success at {episodes} episodes | final entropy (nats) |",
        "|---|---|---|---|---:|---:|",
    ]
    order = [m for m in LEARNERS if m in curves] + [m for m in curves if m not in LEARNERS]
    for method in order:
        s = curves[method]
        greedy = (
            f"{s['greedy_mean']:.3f} {_interval(s['greedy_ci95_over_seeds'])}"
            if "greedy_mean" in s
            else "—"
        )
        at_early = np.mean([c[early] for c in s["curves"]])
        rows.append(
            f"| {LEARNERS.get(method, method)} | {s['final_mean']:.3f} "
            f"{_interval(s['final_ci95_over_seeds'])} | {greedy} | {s['final_pooled']:.3f} "
            f"{_interval(s['final_ci95_pooled'])} | {at_early:.3f} | {s['final_entropy']:.2f} |"
        )
    oracle = doc["oracle"].get(launcher)
    seeds = len(next(iter(curves.values()))["seeds"])
    note = (
        f"\n{launcher}: {seeds} seeds of {doc['settings']['iterations']} × "
        f"{doc['settings']['episodes_per_iteration']} episodes from the uniform gating, each final "
        f"gating on the same {doc['settings']['eval_episodes']} fresh episodes per seed, sampled "
        "and greedy."
    )
    if oracle:
        note += f" Oracle on {oracle['stimuli']} fixed balls: {oracle['success_rate']:.3f}."
    return "\n".join(rows) + "\n" + note + "\n\n" + _provenance(doc)


def map_table(doc: dict, episodes: int | None = None, spec_only: str | None = None) -> str:
    """The convergence-map cells of map studies (``doc["parts"]``).

    Only the cells of ``episodes`` per iteration from the initial gating ``spec_only``, if given.
    """
    rows = [
        "| launcher | variant | initial gating | ε | episodes per iteration | final, sampled "
        "[95% t] | final, greedy | final entropy (nats) |",
        "|---|---|---|---:|---:|---|---|---:|",
    ]
    for part in doc["parts"]:
        for launcher, variants in part["map"].items():
            for variant, specs in variants.items():
                for spec, cells in specs.items():
                    if spec_only is not None and spec != spec_only:
                        continue
                    for c in cells:
                        if episodes is not None and c["episodes_per_iteration"] != episodes:
                            continue
                        greedy = (
                            f"{c['greedy_mean']:.3f} {_interval(c['greedy_ci95_over_seeds'])}"
                            if "greedy_mean" in c
                            else "—"
                        )
                        rows.append(
                            f"| {launcher} | {LEARNERS.get(variant, variant)} | {spec} | "
                            f"{c['epsilon']:g} | {c['episodes_per_iteration']} | "
                            f"{c['final_mean']:.3f} {_interval(c['final_ci95_over_seeds'])} | "
                            f"{greedy} | {c['final_entropy']:.2f} |"
                        )
    lines = "\n".join(_provenance(part) for part in doc["parts"])
    return "\n".join(rows) + "\n\n" + lines


TOY_PROBLEMS = {
    "two_state": "Two-State",
    "single_chain": "Single Chain",
    "double_chain": "Double Chain",
}


def toy_table(doc: dict) -> str:
    """Figure 1's final average rewards: REPS with and without the entropy bound, NAC, PG."""
    plain, bounded = doc["parts"]
    rows = [
        "| problem (optimum) | REPS, entropy bound | REPS | Natural Actor-Critic | vanilla PG |",
        "|---|---|---|---|---|",
    ]

    def cell(result: dict) -> str:
        return f"{result['final']:.3f} ({result['fraction_optimal']:.2f})"

    for key, name in TOY_PROBLEMS.items():
        r = plain[key]
        rows.append(
            f"| {name} ({r['reps']['optimum']:g}) | {cell(bounded[key]['reps'])} | "
            f"{cell(r['reps'])} | {cell(r['nac'])} | {cell(r['vanilla_pg'])} |"
        )
    return "\n".join(rows)


def mountain_car_table(doc: dict) -> str:
    """Figure 2's REPS runs: final median steps per goal episode, with and without the bound."""
    rows = ["| REPS on Mountain Car | entropy bound (nats per update) | final median steps to goal "
            "(quartiles of the last block) |", "|---|---:|---|"]  # fmt: skip
    for label, part in zip(("today's", "with the entropy bound"), doc["parts"], strict=True):
        r, bound = part["reps"], part["meta"]["params"]["reps"].get("entropy_loss")
        q25, q75 = r["steps_curve_q25"][-1], r["steps_curve_q75"][-1]
        rows.append(f"| {label} | {bound if bound is not None else 'none'} | {r['final']:.0f} "
                    f"({q25:.0f}–{q75:.0f}) |")  # fmt: skip
    return "\n".join(rows)


#: Every table: (the docs file, its results file, the renderer).
TABLES: dict[str, tuple[str, str | tuple[str, ...], Callable[[dict], str]]] = {
    "learners-rally": (
        "README.md",
        "learners_study_results.json",
        lambda d: learners_table(d, "rally"),
    ),
    "learners-default": (
        "README.md",
        "learners_study_results.json",
        lambda d: learners_table(d, "default"),
    ),
    "learners-rally-long": (
        "README.md",
        "learners_long_results.json",
        lambda d: learners_table(d, "rally"),
    ),
    "small-batches": (
        "README.md",
        ("small_batches_results.json", "convergence_map_rally_results.json"),
        lambda d: map_table(d, episodes=25, spec_only="uniform"),
    ),
    "mountain-car": (
        "README.md",
        ("mountain_car_reps_results.json", "mountain_car_entropy_results.json"),
        mountain_car_table,
    ),
    "toy": ("README.md", ("toy_results.json", "toy_entropy_results.json"), toy_table),
}


def render(text: str, name: str, table: str) -> str:
    """``text`` with the block of table ``name`` replaced by ``table``."""
    start, end = (re.escape(f"<!-- results:{name}:{edge} -->") for edge in ("start", "end"))
    pattern = re.compile(rf"({start}\n).*?({end})", re.S)
    if not pattern.search(text):
        raise SystemExit(f"no results:{name} block in the docs")
    return pattern.sub(lambda m: m.group(1) + table + "\n" + m.group(2), text)


def _results(root: Path, files: str | tuple[str, ...]) -> dict:
    """One results file, or several as ``{"parts": [...]}`` in order."""
    folder = root / FIGURES.relative_to(ROOT)
    if isinstance(files, str):
        return json.loads((folder / files).read_text())
    return {"parts": [json.loads((folder / f).read_text()) for f in files]}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if a table is stale")
    parser.add_argument("--root", type=Path, default=ROOT, help="the repository (default: this)")
    args = parser.parse_args(argv)
    root = args.root
    stale = []
    docs: dict[str, str] = {}
    for name, (doc_file, results_file, renderer) in TABLES.items():
        text = docs.setdefault(doc_file, (root / doc_file).read_text())
        results = _results(root, results_file)
        docs[doc_file] = render(text, name, renderer(results))
    for doc_file, text in docs.items():
        if text != (root / doc_file).read_text():
            stale.append(doc_file)
            if not args.check:
                (root / doc_file).write_text(text)
    if args.check:
        if stale:
            print(f"stale results tables in {', '.join(stale)}; run {Path(__file__).name}")
            return 1
        print("every results table is the one its results file gives")
        return 0
    print(f"wrote {', '.join(stale) or 'nothing (already current)'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
