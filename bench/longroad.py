"""A long straight road for the scaling runs, built at run time (never committed).

The bundled networks are 4 km long; 250 formations 50 m apart need about 13 km behind
the first one. This builds the same road (four 5 m lanes, 33.33 m/s, edges e0 .. e3,
netconvert options of networks/build.py) with longer edges into a temporary folder.
"""

from __future__ import annotations

import importlib.util
import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _build_module():
    spec = importlib.util.spec_from_file_location("sumo_formation_networks_build",
                                                  ROOT / "networks" / "build.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def build_long_road(length_m: float, out_dir: str | Path) -> Path:
    """A straight four-lane road of about ``length_m`` (edges e0 .. e3, e0 500 m long).

    Returns the path of ``long.net.xml`` in ``out_dir``.
    """
    nb = _build_module()
    rest = max(length_m - 500.0, 300.0) / 3.0
    nb.SECTIONS["long"] = [("e0", "straight", 500.0), ("e1", "straight", rest),
                           ("e2", "straight", rest), ("e3", "straight", rest)]
    if "long" not in nb.NETWORKS:  # NETWORKS is made from SECTIONS at import
        nb.NETWORKS = (*nb.NETWORKS, "long")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    nb.write_sources("long", out)
    shutil.copy(nb.NETWORK_DIR / nb.TYPE_FILE, out / nb.TYPE_FILE)
    return nb.build("long", out, src_dir=out)
