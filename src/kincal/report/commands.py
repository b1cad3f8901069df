"""The command lines the study report prints (every one is run by a test).

* :func:`study_command`: the ``kincal study`` command that reproduces a study, or None when
  its settings are not all reachable through the command's options (a study run through the
  Python API with, e.g., fewer optimiser starts);
* :func:`followup_commands`: re-identify one of the report's data sets with ``kincal
  calibrate``, validate the model on a validation set with ``kincal validate`` and write its
  calibration report with ``kincal report``, run from inside the report folder.

Options with their default value are left out, so that a renamed output option does not
break a printed command: every command writes to its command's default output.
"""

from __future__ import annotations

import dataclasses
import shlex
from collections.abc import Sequence

from kincal.model import Robot
from kincal.robots import aria
from kincal.study import ExperimentConfig, StudyConfig

__all__ = ["CALIBRATION_DIR", "cli_config", "followup_commands", "robot_option", "study_command"]

#: the folder ``kincal calibrate`` writes when no output folder is given
CALIBRATION_DIR = "calibration"


def cli_config(
    seed: int,
    robots: int,
    nongeometric: bool,
    jobs: int,
    validation: int,
    experiment: bool,
    methods: Sequence[str],
    stiffness_factor: float,
) -> StudyConfig:
    """The configuration ``kincal study`` builds from its options (kincal.cli.study)."""
    cfg = StudyConfig(
        seed=seed,
        robots=robots,
        nongeometric=nongeometric,
        jobs=jobs,
        n_region=validation,
        n_workspace=validation,
        mc_region=min(validation, 100),
        mc_workspace=min(validation, 100),
        methods=tuple(methods),
        experiment=ExperimentConfig(enabled=experiment),
    )
    comp = cfg.simulation.compliance
    if stiffness_factor != 1.0 and comp is not None:
        sim = dataclasses.replace(cfg.simulation, compliance=comp.scaled(stiffness_factor))
        cfg = dataclasses.replace(cfg, simulation=sim)
    return cfg


def _is_aria(robot: Robot) -> bool:
    ref = aria()
    return bool(
        robot.name == ref.name
        and robot.parameters.shape == ref.parameters.shape
        and (robot.parameters == ref.parameters).all()
        and (robot.limits == ref.limits).all()
        and (robot.T_base_0 == ref.T_base_0).all()
        and (robot.T_n_tool == ref.T_n_tool).all()
        and (robot.identify_mask == ref.identify_mask).all()
    )


def robot_option(nominal: Robot, model_file: str) -> str:
    """``aria`` when the nominal model is the built-in ARIA, else the written model file."""
    return "aria" if _is_aria(nominal) else model_file


def study_command(config: StudyConfig, nominal: Robot) -> str | None:
    """The ``kincal study`` command whose study has exactly ``config`` (None: there is none).

    Only options that differ from their default are printed.
    """
    if not _is_aria(nominal):
        return None
    default = StudyConfig()
    comp, comp0 = config.simulation.compliance, default.simulation.compliance
    factor = 1.0
    if comp is not None and comp0 is not None and comp0.stiffness[0] != 0.0:
        factor = comp.stiffness[0] / comp0.stiffness[0]
    try:
        rebuilt = cli_config(
            config.seed,
            config.robots,
            config.nongeometric,
            config.jobs,
            config.n_region,
            config.experiment.enabled,
            config.methods,
            factor,
        )
    except ValueError:
        return None
    if rebuilt.to_dict() != config.to_dict():
        return None
    words = ["kincal", "study"]
    if config.seed != default.seed:
        words += ["--seed", str(config.seed)]
    if config.robots != default.robots:
        words += ["--robots", str(config.robots)]
    if not config.nongeometric:
        words.append("--no-nongeometric")
    if config.jobs != default.jobs:
        words += ["--jobs", str(config.jobs)]
    if config.n_region != default.n_region:
        words += ["--validation", str(config.n_region)]
    if not config.experiment.enabled:
        words.append("--no-experiment")
    if tuple(config.methods) != tuple(default.methods):
        words += ["--methods", ",".join(config.methods)]
    if factor != 1.0:
        words += ["--stiffness-factor", repr(factor)]  # repr: the float, read back exactly
    return shlex.join(words)


def followup_commands(
    robot: str, dataset_file: str, validation_file: str
) -> tuple[tuple[str, str], ...]:
    """``(what, command)`` pairs to run inside the report folder, in order."""
    model = f"{CALIBRATION_DIR}/model.yaml"
    return (
        (
            "re-identify a calibration data set (the parameters of Table 3)",
            shlex.join(["kincal", "calibrate", dataset_file, "--robot", robot]),
        ),
        (
            "validate the calibrated model at the unseen validation poses",
            shlex.join(["kincal", "validate", validation_file, "--robot", model]),
        ),
        (
            "the calibration report of that calibration, with the validation set held out",
            shlex.join(["kincal", "report", CALIBRATION_DIR, "--validate", validation_file]),
        ),
    )
