#!/usr/bin/env python3
"""Verdicts of a generated sweep by class: reads OUT/run/*/metrics.json and the
scenario files' descriptions (the classes `avmbench generate` drew).
   scripts/summarise_generated.py SCENARIO_DIR RUN_DIR"""
import collections
import glob
import json
import os
import sys

scen_dir, run_dir = sys.argv[1], sys.argv[2]
rows = []
for m in sorted(glob.glob(os.path.join(run_dir, "*", "metrics.json"))):
    name = os.path.basename(os.path.dirname(m))
    scenario = json.load(open(os.path.join(scen_dir, name + ".json")))
    tags = set(scenario["description"].split(": ", 1)[1].split())
    metrics = json.load(open(m))
    fails = {k for k, v in metrics["metrics"].items() if v.get("verdict") == "fail"}
    rows.append((name, tags, fails))
print(f"{sum(1 for r in rows if not r[2])} of {len(rows)} pass")
metrics = sorted({f for r in rows for f in r[2]})
tags = sorted({t for r in rows for t in r[1]})
print("| class | scenarios | pass | " + " | ".join(f"fail {m}" for m in metrics) + " |")
print("|---" * (3 + len(metrics)) + "|")
for t in tags:
    sel = [r for r in rows if t in r[1]]
    counts = collections.Counter(f for r in sel for f in r[2])
    print(f"| {t} | {len(sel)} | {sum(1 for r in sel if not r[2])} | " + " | ".join(str(counts[m]) for m in metrics) + " |")
