"""Combine ``bench.json`` files from runs on different machines into one plot and a Markdown table.

Ratios are only ever taken within one run (one machine, one invocation): the table shows each
run's own figures side by side, and a ratio column per run against that run's peers.

    python -m bench.merge cpu/bench.json gpu/bench.json --out DIR   # DIR/bench.png, table printed
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from .runner import OURS, _lookup, plot


def merge(docs: list[dict]) -> dict:
    """One document for plotting: a device per hardware name, each (implementation, flames) row from the
    last run that measured it (ratios are never taken across runs: see :func:`markdown`)."""
    merged = dict(docs[0], devices={}, results=[])
    rows = {}
    for doc in docs:
        host = f"{doc['host']['cpu_count']} cores"
        for alias, device in doc["devices"].items():
            name = device["name"] + (f", {host}" if device["kind"] == "cpu" else "")
            merged["devices"][name] = dict(device, name=name)
            for r in doc["results"]:
                if r["device"] == alias:
                    rows[(r["impl"], name, r["flames"], r["mode"])] = dict(r, device=name)
    merged["results"] = list(rows.values())
    return merged


def markdown(docs: list[dict]) -> str:
    """Simulation frames/s per flame count: the report's machines, then each run's devices: ours, then peers.

    A peer's cell adds, in brackets, the fastest of ours on that device in that run over the peer.
    """
    report = docs[0]["report"]
    header = ["flames"] + [f"report {m}" for m in report["fps"]]
    columns = []  # (doc, impl, device alias)
    for doc in docs:
        for alias, device in doc["devices"].items():
            for impl in [*OURS, "numpy", "newton"]:
                if any(r["impl"] == impl and r["device"] == alias and r["mode"] == "sim" for r in doc["results"]):
                    columns.append((doc, impl, alias))
                    label = OURS[impl].label if impl in OURS else f"{impl} (best ours / {impl})"
                    header.append(f"{label}, {device['name']}")
    flames = sorted({r["flames"] for doc in docs for r in doc["results"] if r["mode"] == "sim"})
    lines = ["| " + " | ".join(header) + " |", "|" + "---:|" * len(header)]
    for n in flames:
        cells = [f"{n:,}"]
        for fps in report["fps"].values():
            cells.append(f"{fps[report['flames'].index(n)]:g}" if n in report["flames"] else "")
        for doc, impl, alias in columns:
            row = _lookup(doc["results"], impl, alias, n)
            if row is None:
                cells.append("")
                continue
            text = f"{row['fps']['median']:,.0f}"
            ours = [r["fps"]["median"] for r in doc["results"]
                    if r["impl"] in OURS and r["device"] == alias and r["flames"] == n and r["mode"] == "sim"]
            if impl not in OURS and ours:
                text += f" ({max(ours) / row['fps']['median']:.2f}x)"
            cells.append(text)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="bench.json files")
    parser.add_argument("--out", default=".", help="folder for the combined bench.png")
    args = parser.parse_args(argv)
    docs = [json.loads(Path(p).read_text()) for p in args.runs]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    note = plot(merge(docs), out / "bench.png")
    print(note or f"wrote {out / 'bench.png'}")
    print(markdown(docs))


if __name__ == "__main__":
    main()
