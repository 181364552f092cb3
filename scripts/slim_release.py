"""Apply the release rule to grids released before it: model.zip for the 3 lowest seeds of each
cell, every run's episodes.csv gzipped.

    python scripts/slim_release.py results/reported/*/ [--dry-run]

A released grid is a folder with ``grid.yml`` and ``cells/<cell>__seed<k>/``; other folders
are skipped. Each run keeps ``config.yml``, ``summary.json`` and ``eval.json`` as they are;
``episodes.csv`` becomes ``episodes.csv.gz`` (the same rows, read by ``report`` and the
scripts); the ``model.zip`` of a seed beyond the cell's 3 lowest that have one is deleted (the
grid and the seed train it again). Run it again and it changes nothing.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from offline_llmrl.experiments.release import (  # noqa: E402
    GZIPPED,
    MODEL_SEEDS,
    folder_bytes,
    gzipped,
    mb,
    model_seeds,
)

RUN = re.compile(r"(?P<cell>.+)__seed(?P<seed>\d+)")


def is_released_grid(folder: Path) -> bool:
    return (folder / "grid.yml").is_file() and (folder / "cells").is_dir()


def slim(grid: Path, dry_run: bool = False, keep: int = MODEL_SEEDS) -> dict[str, int]:
    """Apply the rule to the released grid ``grid``; what it removed and gzipped, and its bytes
    before and after."""
    runs: dict[str, dict[int, Path]] = {}
    for run in sorted((grid / "cells").iterdir()):
        m = RUN.fullmatch(run.name)
        if m and run.is_dir():
            runs.setdefault(m["cell"], {})[int(m["seed"])] = run
    before = folder_bytes(grid)
    saved = models = gzips = 0
    for seeds in runs.values():
        with_model = model_seeds([s for s, run in seeds.items() if (run / "model.zip").is_file()],
                                 keep)
        for seed, run in seeds.items():
            model = run / "model.zip"
            if model.is_file() and seed not in with_model:
                models += 1
                saved += model.stat().st_size
                if not dry_run:
                    model.unlink()
            for name, gz_name in GZIPPED.items():
                plain = run / name
                if not plain.is_file():
                    continue
                data = gzipped(plain)
                gzips += 1
                saved += plain.stat().st_size - len(data)
                if not dry_run:
                    (run / gz_name).write_bytes(data)
                    plain.unlink()
    return {"runs": sum(len(s) for s in runs.values()), "models_removed": models,
            "gzipped": gzips, "bytes_before": before, "bytes_after": before - saved}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("grids", nargs="+", type=Path, help="released grid folders")
    ap.add_argument("--dry-run", action="store_true", help="only measure what would go")
    args = ap.parse_args(argv)
    grids = [g for g in args.grids if is_released_grid(g)]
    if not grids:
        ap.error(f"none of {', '.join(map(str, args.grids))} is a released grid (grid.yml and "
                 "cells/); name folders under results/reported/")
    total = [0, 0]
    for g in grids:
        r = slim(g, args.dry_run)
        total[0] += r["bytes_before"]
        total[1] += r["bytes_after"]
        print(f"{g}: {r['runs']} runs, {r['models_removed']} model.zip removed, "
              f"{r['gzipped']} episodes.csv gzipped: {mb(r['bytes_before'])} -> "
              f"{mb(r['bytes_after'])}")
    print(f"{len(grids)} grids: {mb(total[0])} -> {mb(total[1])}"
          + (" (dry run: nothing changed)" if args.dry_run else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
