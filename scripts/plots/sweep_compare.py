#!/usr/bin/env python3
"""Crossing sweeps of several policies on one plot: NMAC rate against crossing angle for the
unequipped aircraft, the rule-based controller and each policy's MCVI controller.

Usage: sweep_compare.py OUT.svg OUT.md LABEL=sweep.json [LABEL=sweep.json ...]
The unequipped and rule-based curves are taken from the first sweep (every sweep flies the
same encounters, seed and angles, so they are the same in all). Writes an SVG and a Markdown
table (rates with 95% intervals)."""
import json
import sys

COLOURS = ["#444444", "#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e"]


def curves(args):
    out = []
    for i, arg in enumerate(args):
        label, path = arg.split("=", 1)
        points = json.load(open(path))["points"]
        for p in points:
            c = p["controller"]
            if c == "mcvi":
                out.append((label, p))
            elif i == 0:
                out.append((c, p))
    named = {}
    for name, p in out:
        named.setdefault(name, []).append(p)
    for ps in named.values():
        ps.sort(key=lambda p: p["angle_deg"])
    return named


def svg(named, path):
    w, h, left, right, top, bottom = 720, 420, 60, 170, 20, 50
    pw, ph = w - left - right, h - top - bottom
    ymax = max(p["nmac"]["ci95"][1] for ps in named.values() for p in ps)
    ymax = max(0.05, round(ymax + 0.05, 1))
    x = lambda a: left + pw * a / 180.0
    y = lambda r: top + ph * (1.0 - r / ymax)
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">',
             f'<rect width="{w}" height="{h}" fill="white"/>']
    for a in range(0, 181, 30):
        parts.append(f'<line x1="{x(a):.1f}" y1="{top}" x2="{x(a):.1f}" y2="{top + ph}" stroke="#ddd"/>')
        parts.append(f'<text x="{x(a):.1f}" y="{top + ph + 16}" text-anchor="middle">{a}°</text>')
    steps = 5
    for k in range(steps + 1):
        r = ymax * k / steps
        parts.append(f'<line x1="{left}" y1="{y(r):.1f}" x2="{left + pw}" y2="{y(r):.1f}" stroke="#ddd"/>')
        parts.append(f'<text x="{left - 6}" y="{y(r) + 4:.1f}" text-anchor="end">{r:.2f}</text>')
    parts.append(f'<text x="{left + pw / 2}" y="{h - 10}" text-anchor="middle">crossing angle</text>')
    parts.append(f'<text x="14" y="{top + ph / 2}" transform="rotate(-90 14 {top + ph / 2})" text-anchor="middle">NMAC rate</text>')
    for i, (name, ps) in enumerate(named.items()):
        colour = COLOURS[i % len(COLOURS)]
        band = " ".join(f"{x(p['angle_deg']):.1f},{y(p['nmac']['ci95'][1]):.1f}" for p in ps)
        band += " " + " ".join(f"{x(p['angle_deg']):.1f},{y(p['nmac']['ci95'][0]):.1f}" for p in reversed(ps))
        parts.append(f'<polygon points="{band}" fill="{colour}" fill-opacity="0.15" stroke="none"/>')
        line = " ".join(f"{x(p['angle_deg']):.1f},{y(p['nmac']['rate']):.1f}" for p in ps)
        parts.append(f'<polyline points="{line}" fill="none" stroke="{colour}" stroke-width="2"/>')
        ly = top + 16 + 18 * i
        parts.append(f'<line x1="{left + pw + 12}" y1="{ly - 4}" x2="{left + pw + 32}" y2="{ly - 4}" stroke="{colour}" stroke-width="2"/>')
        parts.append(f'<text x="{left + pw + 38}" y="{ly}">{name}</text>')
    parts.append("</svg>")
    open(path, "w").write("\n".join(parts) + "\n")


def table(named, path):
    names = list(named)
    angles = [p["angle_deg"] for p in named[names[0]]]
    rows = ["| angle | " + " | ".join(names) + " |", "|---:|" + "---:|" * len(names)]
    for i, a in enumerate(angles):
        cells = []
        for n in names:
            q = named[n][i]["nmac"]
            cells.append(f"{q['rate']:.4f} [{q['ci95'][0]:.4f}, {q['ci95'][1]:.4f}]")
        rows.append(f"| {a:.0f}° | " + " | ".join(cells) + " |")
    open(path, "w").write("\n".join(rows) + "\n")


if __name__ == "__main__":
    if len(sys.argv) < 4:
        sys.exit(__doc__)
    named = curves(sys.argv[3:])
    svg(named, sys.argv[1])
    table(named, sys.argv[2])
