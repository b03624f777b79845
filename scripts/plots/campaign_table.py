#!/usr/bin/env python3
"""Campaign reports (one JSON per line, as `sim campaign --json` prints them with the
controller renamed) as the markdown tables of docs/experiments.md, one per vehicle. 3-D
campaigns (any altitude change) get the altitude change and time columns.
Usage: campaign_table.py CAMPAIGNS.jsonl > campaigns.md"""
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
def p(x):
    return f"{x:.4f}" if x == 0 or x >= 1e-3 else f"{x:.1e}"
def time(m):
    t = m["time_s"]["mean"]
    return "—" if t is None else f"{t:.1f}"
def rr(r):
    v, ci = r["risk_ratio"]["value"], r["risk_ratio"]["ci95"]
    if v is None: return "undefined"
    return f"{v:.3f}" + (f" [{ci[0]:.3f}, {ci[1]:.3f}]" if ci else "")
for vehicle in ["ideal", "multicopter"]:
    sel = [r for r in rows if r["vehicle"] == vehicle]
    if not sel: continue
    print(f"\n### {vehicle} vehicle, {sel[0]['encounters']:,} encounters per row, seed {sel[0]['seed']}\n")
    alt = any(r["metrics"].get("altChange", {}).get("mean", 0) > 0 for r in sel)
    extra_head = " altChange mean / p95, m | time mean, s |" if alt else ""
    print("| scenario | controller | NMAC rate [95% CI] | risk ratio vs unequipped [95% CI] | minDis mean / median, m | maxDvtDis mean, m | incFltDis mean, m | actNum mean | engagements mean / p95 | completion |" + extra_head)
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|" + ("---:|---:|" if alt else ""))
    for r in sel:
        n, m = r["nmac"], r["metrics"]
        print(f"| {r['scenario']} | {r['controller']} | {p(n['rate'])} [{p(n['ci95'][0])}, {p(n['ci95'][1])}] | {rr(r)} "
              f"| {m['minDis']['mean']:.2f} / {m['minDis']['median']:.2f} | {m['maxDvtDis']['mean']:.2f} | {m['incFltDis']['mean']:.2f} "
              f"| {m['actNum']['mean']:.2f} | {m['engagements']['mean']:.2f} / {m['engagements']['p95']:.0f} | {r['completion']['rate']:.4f} |"
              + (f" {m['altChange']['mean']:.2f} / {m['altChange']['p95']:.1f} | {time(m)} |" if alt else ""))
