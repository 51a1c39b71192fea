#!/usr/bin/env python3
"""Verdicts of a generated sweep by class: reads OUT/run/*/metrics.json and the
scenario files' descriptions (the classes `avmbench generate` drew); then the
near-obstacle figures pooled over the scenarios with and without bounce, and
the wrong corner-frames without bounce by the object they were wrong about
(OUT/run/*/{evaluation,results,truth}.jsonl).
   scripts/summarise_generated.py SCENARIO_DIR RUN_DIR"""
import collections
import glob
import json
import math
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


# Near obstacles pooled over the sweep, with and without bounce (a rigid-rig
# assumption every stage makes), and the wrong corner-frames by what they were
# wrong about: a miss by the class of the object whose footprint holds or lies
# nearest the truth's closest point, a false positive by the object nearest
# the reported point ("none" when no footprint lies within 0.5 m).
def segment_distance(a, b, p):
    dx, dy = b[0] - a[0], b[1] - a[1]
    n = dx * dx + dy * dy
    t = 0.0 if n == 0 else max(0.0, min(1.0, ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / n))
    return math.hypot(a[0] + t * dx - p[0], a[1] + t * dy - p[1])


def polygon_distance(poly, p):
    inside, d = False, math.inf
    for i in range(len(poly)):
        a, b = poly[i], poly[(i + 1) % len(poly)]
        d = min(d, segment_distance(a, b, p))
        if (a[1] > p[1]) != (b[1] > p[1]) and p[0] < a[0] + (p[1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1]):
            inside = not inside
    return 0.0 if inside else d


def nearest_class(truth, x, y, min_height_m=0.0):
    pose = truth["world_from_vehicle"]
    c, s = math.cos(pose["yaw_rad"]), math.sin(pose["yaw_rad"])
    p = (pose["x_m"] + c * x - s * y, pose["y_m"] + s * x + c * y)
    best = min(((polygon_distance(o["footprint_world_m"], p), o["class"]) for o in truth["objects"]
                if o["height_m"] > min_height_m), default=None)
    return best[1] if best and best[0] <= 0.5 else "none"


pooled = {False: collections.Counter(), True: collections.Counter()}
wrong = collections.Counter()
skipped = 0
for name, tags, _ in rows:
    folder = os.path.join(run_dir, name)
    paths = [os.path.join(folder, f) for f in ("evaluation.jsonl", "results.jsonl", "truth.jsonl")]
    if not all(os.path.exists(p) for p in paths):
        skipped += 1
        continue
    bounce = "bounce" in tags
    with open(paths[0]) as ev, open(paths[1]) as rs, open(paths[2]) as tr:
        for e, r, t in zip(map(json.loads, ev), map(json.loads, rs), map(json.loads, tr)):
            for c in e["corners"]:
                if not c["available"]:
                    continue
                n = pooled[bounce]
                n["corner-frames"] += 1
                n["negatives"] += not c["truth_present"]
                if c["present"] == c["truth_present"]:
                    continue
                n["wrong"] += 1
                n["false"] += c["present"]
                if bounce:
                    continue
                if c["present"]:
                    o = r["obstacles"][c["corner"]]
                    wrong["false positive", nearest_class(t, o["x_m"], o["y_m"])] += 1
                else:  # (put down to what the truth counts: over 5 cm high)
                    wrong["miss", nearest_class(t, c["truth_x_m"], c["truth_y_m"], 0.05)] += 1
print()
for bounce, n in pooled.items():
    if n["corner-frames"]:
        print(f"near obstacles, scenarios {'with' if bounce else 'without'} bounce: accuracy "
              f"{1 - n['wrong'] / n['corner-frames']:.4f} over {n['corner-frames']} corner-frames, false positives "
              f"{n['false'] / max(1, n['negatives']):.4f} ({n['false']} of {n['negatives']} negatives)")
if skipped:
    print(f"({skipped} runs without their evaluation, results or truth left out)")
if wrong:
    print("wrong corner-frames without bounce, by the object nearest the point: " +
          ", ".join(f"{k[0]} {k[1]} {v}" for k, v in sorted(wrong.items(), key=lambda kv: -kv[1])))
