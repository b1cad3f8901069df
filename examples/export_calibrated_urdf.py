"""Write a calibrated ARIA as a URDF for ROS and as the paper's parameter table.

Run: python examples/export_calibrated_urdf.py [OUT_DIR]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from kincal.io.export import export_robot
from kincal.robots import aria
from kincal.simulation import perturb_parameters


def main(out_dir: Path) -> list[Path]:
    calibrated = perturb_parameters(aria(), rng=np.random.default_rng(3))  # stands in for a result
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for fmt, name in (("urdf", "aria_calibrated.urdf"), ("table", "aria_calibrated.txt")):
        path = out_dir / name
        path.write_text(export_robot(calibrated, fmt, source="example"), encoding="utf-8")
        written.append(path)
    print((out_dir / "aria_calibrated.txt").read_text())
    return written


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("example-out"))
