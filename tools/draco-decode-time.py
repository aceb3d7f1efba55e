#!/usr/bin/env python3
"""Times Draco's decoder as a library call (PyPI DracoPy): every .drc file named on the
command line is read into memory first, then decoded in this process, one after another
(Draco decodes on one thread). Prints one JSON line: {"files", "vertices", "seconds",
"best_of"}; `seconds` is the best of --repeat runs of the whole loop, without interpreter
start-up or file reading. Exit 3 when DracoPy (or numpy) is not installed."""
import json
import sys
import time

try:
    import DracoPy
except ImportError as e:
    print(json.dumps({"error": f"DracoPy not available: {e}"}))
    sys.exit(3)

args = sys.argv[1:]
repeat = 1
if args[:1] == ["--repeat"]:
    repeat = max(1, int(args[1]))
    args = args[2:]
blobs = []
for path in args:
    with open(path, "rb") as f:
        blobs.append(f.read())
best = float("inf")
vertices = 0
for _ in range(repeat):
    t = time.perf_counter()
    vertices = 0
    for b in blobs:
        mesh = DracoPy.decode(b)
        vertices += len(mesh.points)
    best = min(best, time.perf_counter() - t)
print(json.dumps({"files": len(blobs), "vertices": vertices, "seconds": best, "best_of": repeat}))
