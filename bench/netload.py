"""Network load time: ``sumo-formation validate`` on a ~20 MB network vs SUMO loading it.

Builds (in a temporary folder, never committed) a big network: a netgenerate grid
(``--grid.number N``, 3 lanes, internal lanes) joined by netconvert with the paper's
straight road (networks/straight.*, moved 1 km south), so that ``scenarios/paper.toml``
validates on it unchanged but for ``road.network``. Then times, each ``--repeat`` times
(median, wall clock, one process each):

* ``sumo -n NET --no-step-log --end 0`` (SUMO loads the net and stops);
* ``sumo-formation validate scenarios/paper.toml --set road.network=NET`` (Python start,
  imports, the scenario, the road frame of the route from the net: sumo/netread.py);

for the plain ``.net.xml`` and its gzipped copy, and prints a Markdown table with the
ratio (target at most 1.5).

Usage::

    python bench/netload.py                 # grid 36 (about 20 MB), 3 repeats
    python bench/netload.py --grid 60 --repeat 5 --keep /tmp/bignet
"""

from __future__ import annotations

import argparse
import gzip
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def sumo_bin(name: str) -> Path:
    import sumo

    return Path(sumo.SUMO_HOME) / "bin" / name


def build_network(out_dir: Path, grid: int) -> Path:
    """The grid plus the paper's road (edges e0 .. e3), as ``big.net.xml`` in ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, SUMO_HOME=str(sumo_bin("sumo").parent.parent))
    grid_net = out_dir / "grid.net.xml"
    subprocess.run([str(sumo_bin("netgenerate")), "--grid", "--grid.number", str(grid),
                    "--grid.length", "100", "--default.lanenumber", "3",
                    "-o", str(grid_net)], check=True, capture_output=True, env=env)
    nodes = (ROOT / "networks" / "straight.nod.xml").read_text(encoding="utf-8")
    nodes = nodes.replace('y="0"', 'y="-1000"')
    (out_dir / "road.nod.xml").write_text(nodes, encoding="utf-8")
    big = out_dir / "big.net.xml"
    subprocess.run([str(sumo_bin("netconvert")), "--sumo-net-file", str(grid_net),
                    "--node-files", str(out_dir / "road.nod.xml"),
                    "--edge-files", str(ROOT / "networks" / "straight.edg.xml"),
                    "--type-files", str(ROOT / "networks" / "highway4.typ.xml"),
                    "--offset.disable-normalization", "true", "--no-turnarounds", "true",
                    "-o", str(big)], check=True, capture_output=True, env=env)
    grid_net.unlink()
    with open(big, "rb") as src, gzip.open(str(big) + ".gz", "wb", compresslevel=6) as dst:
        shutil.copyfileobj(src, dst)
    return big


def wall(cmd: list[str], repeat: int, env: dict) -> float:
    """Median wall time of ``cmd`` [s] (it must succeed)."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True, env=env)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", type=int, default=36, help="netgenerate --grid.number")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--keep", type=Path, help="build (or reuse) the network here")
    a = ap.parse_args(argv)
    tmp = None
    if a.keep is not None:
        folder = a.keep
    else:
        tmp = tempfile.TemporaryDirectory(prefix="netload-")
        folder = Path(tmp.name)
    try:
        big = folder / "big.net.xml"
        if not big.is_file() or not Path(str(big) + ".gz").is_file():
            build_network(folder, a.grid)
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        env.pop("SUMO_HOME", None)
        rows = []
        for net in (big, Path(str(big) + ".gz")):
            t_sumo = wall([str(sumo_bin("sumo")), "-n", str(net), "--no-step-log",
                           "--end", "0"], a.repeat, env)
            t_val = wall([sys.executable, "-m", "sumo_formation", "validate",
                          str(ROOT / "scenarios" / "paper.toml"),
                          "--set", f"road.network={net.resolve()}"], a.repeat, env)
            rows.append((net.name, net.stat().st_size / 1e6, t_sumo, t_val))
        print(f"Network: netgenerate --grid --grid.number {a.grid} --grid.length 100 "
              f"--default.lanenumber 3, joined with networks/straight.* (netconvert); "
              f"median of {a.repeat} runs, wall clock.\n")
        print("| network | size [MB] | `sumo -n NET --end 0` [s] | "
              "`sumo-formation validate` [s] | ratio |")
        print("| --- | ---: | ---: | ---: | ---: |")
        for name, size, t_sumo, t_val in rows:
            print(f"| {name} | {size:.1f} | {t_sumo:.2f} | {t_val:.2f} | {t_val / t_sumo:.2f} |")
    finally:
        if tmp is not None:
            tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
