"""``make bench``: run every ``bench/bench_*.py`` and print one table.

Each module exposes ``run(quick=False) -> list[dict]`` with keys ``name``, ``value``,
``unit``, ``target``, ``baseline`` (the side-by-side figure measured in the same
run), ``ok`` and ``note``. Results are printed as markdown and written to
``out/bench.json``. Usage: ``python bench/run.py [--quick] [--only NAME ...]``.

Each module runs in a fresh process of the same interpreter, so one topic's leftovers
(a render scene, Blender's worker threads, a warm or fragmented heap) never colour the
next topic's figures.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))


def machine():
    """One line describing this machine and the software measured."""
    import numpy
    import scipy

    try:
        import bpy

        blender = bpy.app.version_string
    except ImportError:
        blender = "none"
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (f"{cpu}, {os.cpu_count()} cores; Python {platform.python_version()}, "
            f"numpy {numpy.__version__}, scipy {scipy.__version__}, Blender {blender}")


def main(argv=None):
    """Run the benchmarks.

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments.

    Returns
    -------
    int
        0 if every figure meets its target, 1 otherwise.
    """
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller sizes (smoke run)")
    ap.add_argument("--only", nargs="*", help="run only these modules (e.g. solver rig)")
    ap.add_argument("--out", default="out/bench.json")
    ap.add_argument("--child", metavar="MODULE", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:  # one module in this process: its rows as JSON on the last line
        print(json.dumps(_run_module(HERE / args.child, args.quick), default=str))
        return 0
    rows = []
    print(f"Machine: {machine()}\n")
    for path in sorted(HERE.glob("bench_*.py")):
        topic = path.stem[len("bench_"):]
        if args.only and topic not in args.only:
            continue
        t0 = time.perf_counter()
        print(f"running {path.name} ...", file=sys.stderr, flush=True)
        cmd = [sys.executable, str(Path(__file__).resolve()), "--child", path.name]
        if args.quick:
            cmd.append("--quick")
        proc = subprocess.run(cmd, stdout=subprocess.PIPE, text=True)
        # The rows are the last JSON line (Blender may print other lines, even at exit).
        lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("[{")]
        if proc.returncode != 0 or not lines:
            rows.append({"topic": topic, "name": f"{path.name} failed", "value": float("nan"),
                         "unit": "", "target": None, "baseline": None, "ok": False,
                         "note": f"exit status {proc.returncode}"})
            continue
        for row in json.loads(lines[-1]):
            row.setdefault("topic", topic)
            rows.append(row)
        print(f"  {path.name}: {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    print("| topic | measure | value | target | baseline (same run) | ok | note |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        v = r["value"]
        val = f"{v:.3g} {r['unit']}" if isinstance(v, float) else f"{v} {r['unit']}"
        print(f"| {r['topic']} | {r['name']} | {val} | {r.get('target') or ''} | "
              f"{r.get('baseline') or ''} | {'yes' if r.get('ok') else 'NO'} | "
              f"{r.get('note') or ''} |")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"machine": machine(), "rows": rows}, indent=2, default=str))
    return 0 if all(r.get("ok") for r in rows) else 1


def _run_module(path, quick):
    spec = importlib.util.spec_from_file_location(path.stem, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.run(quick=quick)


if __name__ == "__main__":
    sys.exit(main())
