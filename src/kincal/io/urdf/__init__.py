"""URDF at kincal's edge: import a serial chain, export a model, patch calibrated origins.

* :mod:`kincal.io.urdf.importer`: a chain between two links of a URDF -> an exact Hayati/mDH
  :class:`~kincal.model.Robot` (:func:`import_urdf`, ``docs/conventions.md``).
* :mod:`kincal.io.urdf.export`: a model -> a URDF with the same FK (:func:`urdf_from_robot`).
* :mod:`kincal.io.urdf.patch`: calibrated joint origins written into an existing URDF
  (:func:`update_urdf_file`, ``docs/export.md``).
* :mod:`kincal.io.urdf.parse`: the URDF XML reader shared by the three.
"""

from __future__ import annotations

from kincal.io.urdf.export import (
    constant_link_transforms,
    urdf_from_robot,
    xyz_rpy_exact_from_transform,
)
from kincal.io.urdf.importer import (
    CONTINUOUS_LIMIT_RAD,
    PARALLEL_TOL_RAD,
    UrdfChain,
    import_urdf,
    import_urdf_text,
    urdf_chain,
)
from kincal.io.urdf.parse import UrdfJoint, UrdfModel, parse_urdf
from kincal.io.urdf.patch import (
    UrdfJointUpdate,
    plan_urdf_update,
    update_urdf_file,
    update_urdf_joints,
)

__all__ = [
    "CONTINUOUS_LIMIT_RAD",
    "PARALLEL_TOL_RAD",
    "UrdfChain",
    "UrdfJoint",
    "UrdfJointUpdate",
    "UrdfModel",
    "constant_link_transforms",
    "import_urdf",
    "import_urdf_text",
    "parse_urdf",
    "plan_urdf_update",
    "update_urdf_file",
    "update_urdf_joints",
    "urdf_chain",
    "urdf_from_robot",
    "xyz_rpy_exact_from_transform",
]
