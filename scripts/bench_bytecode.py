"""What the set-up's byte-code saves each Python process, side by side from one process: fresh
interpreters import the modules a training run or a CLI call needs, once reading the ``.pyc``
files ``scripts/setup.sh`` writes (``compileall``), once compiling every module from source, as
each process did before when ``PYTHONDONTWRITEBYTECODE`` is set (these machines set it, so an
import never writes the ``.pyc`` it compiled). Both run with ``PYTHONDONTWRITEBYTECODE=1``; the
from-source run points ``-X pycache_prefix`` at an empty folder, so no ``.pyc`` is found.

    python scripts/bench_bytecode.py [--repeats 3] [--json]

The figure is the median wall time of one interpreter's imports, and the ratio of the two.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

# what `offline-llmrl train` and a test worker import first; the CLI alone is the second row
IMPORTS = {
    "train (torch, SB3, highway-env, the CLI)":
        "import torch, stable_baselines3, highway_env, offline_llmrl.cli",
    "the CLI alone (offline-llmrl --help)": "import offline_llmrl.cli",
}


def _once(code: str, prefix: str | None) -> float:
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    cmd = [sys.executable, *(["-X", f"pycache_prefix={prefix}"] if prefix else []), "-c", code]
    t = time.perf_counter()
    subprocess.run(cmd, env=env, check=True)
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as empty:
        for name, code in IMPORTS.items():
            cached, source = [], []
            for _ in range(args.repeats):  # interleaved, so a busy spell hits both alike
                cached.append(_once(code, None))
                source.append(_once(code, empty))
            rows.append({"imports": name, "bytecode_s": statistics.median(cached),
                         "from_source_s": statistics.median(source),
                         "ratio": statistics.median(source) / statistics.median(cached)})
    machine = {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
               "python": platform.python_version(), "repeats": args.repeats}
    if args.json:
        print(json.dumps({"machine": machine, "rows": rows}, indent=2))
        return
    print(f"{machine['cores']} cores, Python {machine['python']}, median of {args.repeats}")
    print("| imports | from byte-code [s] | from source [s] | ratio |")
    print("|---|---|---|---|")
    for r in rows:
        print(f"| {r['imports']} | {r['bytecode_s']:.2f} | {r['from_source_s']:.2f} | "
              f"{r['ratio']:.1f}x |")


if __name__ == "__main__":
    main()
