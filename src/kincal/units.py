"""Unit constants and the paper's default magnitudes, in SI units and radians.

kincal computes in metres and radians. Millimetres and degrees exist only at the edges (files,
the command line, reports), and every name that holds them says so (``x_mm``, ``q_deg``).
The constants below are the size of one unit in SI: ``x_mm * MM`` is metres, ``x / MM`` is
millimetres; ``angle_deg * DEG`` is radians. Convert radians to degrees with ``np.degrees``
(bit-identical to multiplying by ``180 / pi``).
"""

from __future__ import annotations

import math

__all__ = [
    "COMPLIANCE_SPAN_PRISMATIC",
    "COMPLIANCE_SPAN_REVOLUTE",
    "DEG",
    "MANUFACTURING_ANGLE",
    "MANUFACTURING_LENGTH",
    "MM",
    "REQUIREMENT_ORIENTATION",
    "REQUIREMENT_POSITION",
    "SIGMA_JOINT",
    "SIGMA_POS",
    "SIGMA_ROT",
]

#: one millimetre [m]
MM = 1e-3
#: one degree [rad]
DEG = math.pi / 180.0

#: manufacturing errors of a link (paper sec. 2.4: "up to 5 mm ... and up to 5 deg") [m]
MANUFACTURING_LENGTH = 5e-3
#: [rad]
MANUFACTURING_ANGLE = math.radians(5.0)

#: expected size of a joint compliance ``c_i`` of a revolute joint [rad/(N m)]: a joint of
#: 1,000 N m/rad (ARIA's stiffest is 1.5e4, its wrist 2e3). Compliances are not manufacturing
#: errors; this is their scale in column scaling and the width of OPT1's interval.
COMPLIANCE_SPAN_REVOLUTE = 1e-3
#: ... of a prismatic joint [m/N]: an axis of 1e6 N/m
COMPLIANCE_SPAN_PRISMATIC = 1e-6

#: declared measurement noise, one standard deviation per coordinate [m]
SIGMA_POS = 1e-4
#: [rad]
SIGMA_ROT = math.radians(0.05)
#: encoder noise, one standard deviation per joint (the fixture evaluation's default) [rad]
SIGMA_JOINT = 1e-5

#: accuracy requirement of the biopsy needle tip (paper sec. 2.4, eq. 3): 1 mm [m] ...
REQUIREMENT_POSITION = 1e-3
#: ... and 0.66 deg [rad]
REQUIREMENT_ORIENTATION = math.radians(0.66)
