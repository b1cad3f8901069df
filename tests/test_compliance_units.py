"""Joint compliances are neither lengths nor angles: units, scales, bounds and reports.

A compliance ``c_i`` is in rad/(N m) (revolute) or m/N (prismatic). Before this file, code that
asked "length or angle?" treated it as an angle: manufacturing perturbations of +-5 deg
(0.087 rad/(N m), 40 times ARIA's softest joint), OPT1 intervals and column scales of 5 deg,
and reports showing it in degrees.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from conftest import random_robot
from kincal.dataset import Dataset
from kincal.identification import identify
from kincal.observability import column_scales
from kincal.report.numbers import display, parameter_unit
from kincal.robots import aria
from kincal.simulation import perturb_parameters
from kincal.spatial import exp_so3
from kincal.units import (
    COMPLIANCE_SPAN_PRISMATIC,
    COMPLIANCE_SPAN_REVOLUTE,
    MANUFACTURING_ANGLE,
    MANUFACTURING_LENGTH,
)
from test_compliance import compliance_case, with_random_masses


def test_parameter_units_and_spans_name_the_compliances() -> None:
    """On a robot with a prismatic joint and masses: lengths are m, angles rad, c of the
    prismatic joint m/N and of the revolute joints rad/(N m); the spans follow the same split,
    and ``is_length``, ``is_angle``, ``is_compliance`` partition the parameter vector."""
    rng = np.random.default_rng(3)
    robot = with_random_masses(random_robot(rng, prismatic=True), rng)
    assert robot.has_masses and not robot.revolute.all()
    kinds = robot.is_length.astype(int) + robot.is_angle + robot.is_compliance
    assert np.all(kinds == 1)
    spans = robot.parameter_spans(MANUFACTURING_LENGTH, MANUFACTURING_ANGLE)
    for k, name in enumerate(robot.parameter_names):
        unit = robot.parameter_unit(name)
        if robot.is_length[k]:
            assert (unit, spans[k]) == ("m", MANUFACTURING_LENGTH), name
        elif robot.is_angle[k]:
            assert (unit, spans[k]) == ("rad", MANUFACTURING_ANGLE), name
        else:
            revolute = robot.revolute[int(name[1:]) - 1]
            assert unit == ("rad/(N m)" if revolute else "m/N"), name
            assert spans[k] == (COMPLIANCE_SPAN_REVOLUTE if revolute else COMPLIANCE_SPAN_PRISMATIC)
    np.testing.assert_array_equal(
        column_scales(robot, list(robot.parameter_names)), spans
    )  # the identification's column scaling uses the same scales


def test_a_robot_without_masses_keeps_lengths_and_angles() -> None:
    """ARIA without masses: every parameter is a length or an angle, spans as before."""
    robot = aria()
    assert not robot.is_compliance.any()
    spans = robot.parameter_spans(2.0, 3.0)
    np.testing.assert_array_equal(spans, np.where(robot.is_length, 2.0, 3.0))


def test_perturbation_leaves_compliances_at_nominal() -> None:
    """Manufacturing errors perturb the identified geometry (up to 5 mm / 5 deg) and never the
    compliances, even when they are identified."""
    _, model, _ = compliance_case(0, 10)
    assert model.is_compliance[model.identify_mask].any()
    virtual = perturb_parameters(model, rng=1)
    moved = virtual.parameters != model.parameters
    assert not moved[model.is_compliance].any()
    geometric = model.identify_mask & ~model.is_compliance
    assert moved[geometric].all()


def test_reports_show_compliances_in_their_own_unit() -> None:
    """The reports' unit and display value: mm and deg for geometry, a compliance as it is."""
    _, model, _ = compliance_case(0, 10)
    assert parameter_unit(model, "d1") == "mm" and display(model, "d1", 0.002) == 2.0
    assert parameter_unit(model, "theta2") == "deg"
    assert parameter_unit(model, "c2") == "rad/(N m)"
    assert display(model, "c2", 1.5e-4) == 1.5e-4


def test_opt1_keeps_a_rigid_joints_compliance_non_negative() -> None:
    """A virtual ARIA whose wrist joint 6 is rigid (c6 = 0), measured with noise: OLS's c6 is
    negative for some noise draws (the first such seed is used); OPT1's interval stops at 0,
    so its c6 is >= 0 and its geometry stays close to OLS's."""
    true, model, q = compliance_case(0, 40)
    comp = true.compliance.copy()
    comp[5] = 0.0
    true = dataclasses.replace(true, compliance=comp)
    clean = Dataset.simulate(true, q)
    k6 = model.identified_names.index("c6")
    for seed in range(20):
        rng = np.random.default_rng(seed)
        T = clean.T.copy()
        T[:, :3, 3] += rng.normal(0.0, 1e-4, (len(q), 3))
        T[:, :3, :3] = exp_so3(rng.normal(0.0, np.deg2rad(0.05), (len(q), 3))) @ T[:, :3, :3]
        ds = Dataset(q=clean.q, T=T)
        ols = identify(model, ds, "ols", detect_outliers=False)
        if ols.x[k6] < 0:
            break
    else:
        pytest.fail("no seed in 0..19 gave a negative OLS c6")
    opt1 = identify(model, ds, "opt1", detect_outliers=False)
    assert opt1.success, opt1.message
    assert opt1.x[k6] >= 0.0
    geo = ~model.is_compliance[model.identify_mask]
    assert np.max(np.abs(opt1.x[geo] - ols.x[geo])) < 1e-3
