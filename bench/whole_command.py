#!/usr/bin/env python3
"""The whole `illum shade` command, process start to file written, for one or more
builds side by side.

    bench/whole_command.py [--runs 7] [--lights 1] ILLUM [ILLUM...]

Writes the demo's 1920x1080 G-buffer and scene with the first build (once, into
target/whole-command/), keeps the scene's first LIGHTS lights, then runs
`illum shade --backend gpu|cpu` under /usr/bin/time, every build and backend in turn,
RUNS rounds. Prints per build and backend the median wall time (with the fastest and
slowest run), the median of each round's ratio to the first
build's wall time, the median peak RSS, the median CPU time (user + system) and the median of each stage `illum shade` reports
on its second line.
"""

import argparse
import json
import os
import re
import statistics
import subprocess
import sys

STAGES = re.compile(
    r"read (\d+) ms, plan (\d+) ms, shade (\d+) ms \(upload (\d+), compile (\d+), "
    r"compute (\d+), readback (\d+)\), write (\d+) ms"
)
STAGE_NAMES = ["read", "plan", "shade", "upload", "compile", "compute", "readback", "write"]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--lights", type=int, default=1)
    ap.add_argument("--dir", default="target/whole-command")
    ap.add_argument("builds", nargs="+")
    a = ap.parse_args()
    os.makedirs(a.dir, exist_ok=True)
    g, s = os.path.join(a.dir, "g.exr"), os.path.join(a.dir, "s.json")
    if not os.path.exists(g):
        subprocess.run(
            [a.builds[0], "demo", "--size", "1920x1080", "--write-gbuffer", g,
             "--write-scene", s, "--out", os.path.join(a.dir, "demo.png")],
            check=True, stdout=subprocess.DEVNULL,
        )
    with open(s) as f:
        scene = json.load(f)
    scene["lights"] = (scene["lights"] * a.lights)[: a.lights]
    scene_path = os.path.join(a.dir, f"s{a.lights}.json")
    with open(scene_path, "w") as f:
        json.dump(scene, f)
    results = {}
    for r in range(a.runs):
        for k, build in enumerate(a.builds):
            for backend in ["gpu", "cpu"]:
                out = os.path.join(a.dir, f"out-{k}-{backend}.exr")
                timing = os.path.join(a.dir, "time.txt")
                p = subprocess.run(
                    ["/usr/bin/time", "-f", "%e %M %U %S", "-o", timing, build, "shade",
                     "--gbuffer", g, "--scene", scene_path, "--out", out, "--backend", backend],
                    capture_output=True, text=True,
                )
                if p.returncode != 0:
                    sys.exit(f"{build} shade --backend {backend} failed: {p.stderr}")
                with open(timing) as f:
                    wall, rss_kb, user, system = f.read().split()[-4:]
                stages = STAGES.search(p.stdout)
                row = results.setdefault(
                    (k, backend), {"wall": [], "rss": [], "cpu": [], "stages": []}
                )
                row["wall"].append(float(wall))
                row["rss"].append(int(rss_kb) / 1024)
                row["cpu"].append(float(user) + float(system))
                row["stages"].append([int(x) for x in stages.groups()] if stages else None)
                print(f"round {r + 1}/{a.runs}: {build} {backend}: {wall} s, "
                      f"{int(rss_kb) / 1024:.0f} MiB", file=sys.stderr)
    print(f"| build | backend | wall s (median) | fastest–slowest | wall / first build's | "
          f"peak RSS MiB (median) | CPU s (median) | "
          + " | ".join(f"{n} ms" for n in STAGE_NAMES) + " |")
    print("|---|---|---|---|---|---|---|" + "---|" * len(STAGE_NAMES))
    for (k, backend), row in sorted(results.items()):
        stages = [x for x in row["stages"] if x]
        medians = [statistics.median(col) for col in zip(*stages)] if stages else []
        # Round by round against the first build: the two ran seconds apart.
        first = results[(0, backend)]["wall"]
        ratio = statistics.median(w / f for w, f in zip(row["wall"], first))
        print(f"| {a.builds[k]} | {backend} | {statistics.median(row['wall']):.2f} | "
              f"{min(row['wall']):.2f}–{max(row['wall']):.2f} | {ratio:.2f} | "
              f"{statistics.median(row['rss']):.0f} | {statistics.median(row['cpu']):.2f} | "
              + " | ".join(f"{m:.0f}" for m in medians) + " |")


if __name__ == "__main__":
    main()
