#!/usr/bin/env python3
"""The vertical rule as a policy graph, for comparison with a solved 3-D policy: climb away
from a closing intruder predicted just below own altitude at the closest approach (within
the altitude bin under 0), descend away from one predicted just above, otherwise hand back
(the released aircraft keeps its altitude while an intruder is seen and then returns to the
mission's). Three nodes: release, climb, descend; entered and followed by the same rule.
It is written for the model of TEMPLATE (a 3-D policy file: its model, sensor and names) and
flies through the same executor as any policy (`sim campaign --policy OUT.json`). Its
`bounds` are TEMPLATE's, not its own: `policy eval OUT.json` gives its value.
Usage: vertical_rule.py TEMPLATE.json OUT.json"""
import json, re, sys

template = json.load(open(sys.argv[1]))
actions = template["actions"]
climb, descend = actions.index("climb"), actions.index("descend")
BOUND = r"(-?inf|-?[0-9.]+)"
# The vertical-rate bin, when the sensor has one, does not enter the rule.
NAME = re.compile(r".*/(in|out)/a" + BOUND + "-" + BOUND + "(?:/v" + BOUND + "-" + BOUND + ")?$")


def node(observation):
    """1 (climb), 2 (descend) or None (release) for an observation name."""
    m = NAME.match(observation)
    if not m or m.group(1) != "in":
        return None
    low, high = float(m.group(2)), float(m.group(3))
    if -float("inf") < low < 0 and high <= 0:
        return 1
    if 0 <= low and high < float("inf"):
        return 2
    return None


entry = [node(o) for o in template["observations"]]
if 1 not in entry or 2 not in entry:
    sys.exit(f"{sys.argv[1]}: no altitude bins just below and just above own altitude to act on")
successors = [e if e is not None else 0 for e in entry]
rule = {k: v for k, v in template.items() if k != "digest"}
rule["start"] = {"by_observation": entry}
rule["nodes"] = [
    {"id": 0, "terminal": True},
    {"id": 1, "action": climb, "next": successors},
    {"id": 2, "action": descend, "next": successors},
]
with open(sys.argv[2], "w") as f:
    json.dump(rule, f, indent=2)
    f.write("\n")
