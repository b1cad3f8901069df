"""OptiTrack Motive CSV exports (format 1.2x): read, write, and poses in the robot base.

One idea per module:

* :mod:`~kincal.io.motive.conventions`: the export's labels, length units and Y-up axes;
* :mod:`~kincal.io.motive.take`: the take model, :class:`MotiveTake` and
  :class:`MotiveRigidBody` (SI units, read-only arrays, NaN where occluded);
* :mod:`~kincal.io.motive.cells`: CSV rows with line numbers, cells to floats;
* :mod:`~kincal.io.motive.reader`: :func:`read_motive_csv` (the format is described there
  and in ``docs/motive.md``);
* :mod:`~kincal.io.motive.writer`: :func:`write_motive_csv`, its inverse;
* :mod:`~kincal.io.motive.body_poses`: :func:`probe_pose_in_base` (paper, sec. 5.1, Fig. 9)
  and :func:`pose_from_markers`;
* :mod:`~kincal.io.motive.joints`: the joints file of an import;
* :mod:`~kincal.io.motive.to_dataset`: :func:`import_motive`, a take and the joint values to a
  calibration dataset.
"""

from __future__ import annotations

from kincal.io.motive.body_poses import MarkerPoseFit, pose_from_markers, probe_pose_in_base
from kincal.io.motive.conventions import LENGTH_UNITS, R_ZUP_YUP
from kincal.io.motive.reader import read_motive_csv
from kincal.io.motive.take import MotiveRigidBody, MotiveTake
from kincal.io.motive.to_dataset import PROBE_LEVER_M, MotiveImport, import_motive
from kincal.io.motive.writer import write_motive_csv

__all__ = [
    "LENGTH_UNITS",
    "PROBE_LEVER_M",
    "R_ZUP_YUP",
    "MarkerPoseFit",
    "MotiveImport",
    "MotiveRigidBody",
    "MotiveTake",
    "import_motive",
    "pose_from_markers",
    "probe_pose_in_base",
    "read_motive_csv",
    "write_motive_csv",
]
