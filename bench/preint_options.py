"""`python -m bench.preint_options`: the pre-integration options of issue 17, measured on segments.

The 2D (front, back) table the service used until commit 24db40c (read from git history, 256 and 1024
nodes over the data range) against the exact integration over the TF's pieces that replaced it
(server/core/preintegration.py), on segments of world length 0.5 through the bench's spike TF
(bench/scenes.py spike_tf: widths 1, 2, 5 data units, uint16 data [0, 65535]), value changes up to 800
units; the truth is server/core/reference_linear.py with 2000 sub-parts per part. Prints build time per
TF and the segments' RMSE / max over (C, alpha). Needs the repository's git history.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.scenes import spike_tf
from server.core.preintegration import integrate_segments, tf_pieces
from server.core.reference_linear import composite_linear

TABLE_COMMIT = "24db40c~1"  # the last commit with the 2D table


def old_table_module():
    root = Path(__file__).resolve().parents[1]
    src = subprocess.run(["git", "show", f"{TABLE_COMMIT}:server/core/preintegration.py"], cwd=root,
                         check=True, capture_output=True, text=True).stdout
    path = Path(tempfile.mkdtemp()) / "table_preintegration.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("table_preintegration", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["table_preintegration"] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def main() -> int:
    tf = spike_tf()
    d, n = 0.5, 400
    rng = np.random.default_rng(0)
    centres = np.array([20000.37, 33000.71, 46000.13])
    front = rng.choice(centres, n) + rng.uniform(-400, 400, n)
    back = front + rng.uniform(-400, 400, n)
    truth = composite_linear(tf["color"], tf["opacity"], tf["unit_distance"], front, back, np.full(n, d),
                             parts=2000)
    old = old_table_module()
    print(f"{'option':32} {'build ms':>10} {'RMSE':>10} {'max':>10}")
    for nodes in (256, 1024):
        t = time.perf_counter()
        table = old.build_preintegrated(tf["color"], tf["opacity"], tf["unit_distance"], d, (0, 65535), True,
                                        nodes=nodes)
        ms = (time.perf_counter() - t) * 1e3
        e = np.abs(table.lookup(front, back) - truth)
        print(f"{f'2D table, {nodes} nodes':32} {ms:10.1f} {np.sqrt(np.mean(e**2)):10.2e} {e.max():10.2e}")
    t = time.perf_counter()
    pieces = tf_pieces(tf["color"], tf["opacity"])
    ms = (time.perf_counter() - t) * 1e3
    e = np.abs(integrate_segments(pieces, front, back, d, tf["unit_distance"]) - truth)
    name = f"exact parts ({pieces.count} pieces)"
    print(f"{name:32} {ms:10.2f} {np.sqrt(np.mean(e**2)):10.2e} {e.max():10.2e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
