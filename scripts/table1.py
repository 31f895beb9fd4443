#!/usr/bin/env python3
"""Merges the JSON lines of several `bench_ap --json` runs into the paper's Table 1, as
Markdown and as an SVG picture (standard library only).

  python3 scripts/table1.py --out docs/table1 run-oracle.txt run-random.txt ...

Lines that are not bench_ap JSON objects are ignored, so whole bench_ap outputs can be
passed. Writes OUT.md and OUT.svg; rows in the order the detectors first appear.
"""
import argparse
import html
import json
import sys

SPLITS = ["seen", "similar", "novel", "mean"]
COLS = [("ap", "AP"), ("ap_08", "AP0.8"), ("ap_04", "AP0.4")]


def load(paths):
    rows = {}
    for path in paths:
        with open(path) as f:
            for line in f:
                line = line.strip()
                if not line.startswith("{"):
                    continue
                try:
                    r = json.loads(line)
                except json.JSONDecodeError:
                    continue
                if {"detector", "split", "ap"} <= set(r):
                    rows.setdefault(r["detector"], {})[r["split"]] = r
    return rows


def cell(r, key, fmt="{:.2f}"):
    return fmt.format(r[key]) if r is not None and key in r else "–"


def markdown(rows):
    head = "| detector | " + " | ".join(f"{s} {c}" for s in SPLITS for _, c in COLS)
    head += " | scene AP (mean) | images | ms/target |"
    sep = "|" + "---|" * (1 + len(SPLITS) * len(COLS) + 3)
    out = [head, sep]
    for det, by in rows.items():
        vals = [cell(by.get(s), k) for s in SPLITS for k, _ in COLS]
        last = by.get("mean") or next(iter(by.values()))
        out.append(f"| {det} | " + " | ".join(vals) + f" | {cell(last, 'scene_ap')} | "
                   f"{cell(last, 'images', '{}')} | {cell(last, 'ms_per_target', '{:.0f}')} |")
    return "\n".join(out) + "\n"


def svg(rows):
    cw, ch, w0 = 62, 26, 150
    ncol = len(SPLITS) * len(COLS) + 3
    width = w0 + cw * ncol + 10
    height = ch * (len(rows) + 2) + 10
    p = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
         f'font-family="sans-serif" font-size="13">',
         f'<rect width="{width}" height="{height}" fill="white"/>']

    def text(x, y, s, bold=False, anchor="middle"):
        weight = ' font-weight="bold"' if bold else ""
        p.append(f'<text x="{x}" y="{y}" text-anchor="{anchor}"{weight}>{html.escape(s)}</text>')

    for i, s in enumerate(SPLITS):
        x = w0 + cw * len(COLS) * i
        p.append(f'<rect x="{x}" y="5" width="{cw * len(COLS)}" height="{ch}" '
                 f'fill="{"#eef" if i % 2 == 0 else "#efe"}"/>')
        text(x + cw * len(COLS) / 2, 5 + ch * 0.7, s, bold=True)
    extra = ["scene AP", "images", "ms/target"]
    for j, (_, c) in enumerate([c for _ in SPLITS for c in COLS] + [(None, e) for e in extra]):
        text(w0 + cw * j + cw / 2, 5 + ch * 1.7, c, bold=True)
    text(10, 5 + ch * 1.7, "detector", bold=True, anchor="start")
    best = {}
    for s in SPLITS:
        vals = [by[s]["ap"] for by in rows.values() if s in by]
        best[s] = max(vals) if vals else None
    for r, (det, by) in enumerate(rows.items()):
        y = 5 + ch * (r + 2.7)
        if r % 2 == 0:
            p.append(f'<rect x="5" y="{y - ch * 0.7}" width="{width - 10}" height="{ch}" fill="#f6f6f6"/>')
        text(10, y, det, anchor="start")
        j = 0
        for s in SPLITS:
            for k, _ in COLS:
                v = by.get(s)
                bold = k == "ap" and v is not None and best[s] is not None and v["ap"] == best[s]
                text(w0 + cw * j + cw / 2, y, cell(v, k), bold=bold)
                j += 1
        last = by.get("mean") or next(iter(by.values()))
        for k, fmt in (("scene_ap", "{:.2f}"), ("images", "{}"), ("ms_per_target", "{:.0f}")):
            text(w0 + cw * j + cw / 2, y, cell(last, k, fmt))
            j += 1
    p.append("</svg>")
    return "\n".join(p) + "\n"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="output prefix (writes .md and .svg)")
    ap.add_argument("runs", nargs="+", help="bench_ap --json outputs")
    args = ap.parse_args()
    rows = load(args.runs)
    if not rows:
        sys.exit("table1.py: no bench_ap JSON lines in the inputs")
    with open(args.out + ".md", "w") as f:
        f.write(markdown(rows))
    with open(args.out + ".svg", "w") as f:
        f.write(svg(rows))
    print(markdown(rows), end="")


if __name__ == "__main__":
    main()
