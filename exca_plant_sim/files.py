# SPDX-License-Identifier: Apache-2.0
"""The scenario and fault files of ``config/`` (plain YAML data, not ROS parameter files).

Pure (no ROS): ``plant_sim`` reads them through its parameters ``scenario_file`` and
``faults_file``; ``exca_eval`` reads its scenarios (``--scenario NAME`` is the file
``scenarios/NAME.yaml``, exca_funnel_control.evaluation.closed_loop.make_scenario) and
``--faults`` through them. A name is a path, or a file under the package's ``config/``
(``faults/freeze.yaml``).
"""
from __future__ import annotations

from pathlib import Path

import yaml

from exca_funnel_control.model.resources import config_path
from exca_plant_sim.faults import FaultSchedule
from exca_plant_sim.scenario import Scenario


def load_scenario(name: str) -> Scenario:
    """Return a scenario from a YAML file (see config/scenarios/); '' is no scenario."""
    if not name:
        return Scenario(name='none')
    path, data = _load_mapping(name, 'a mapping with torque_steps and/or payloads')
    return Scenario.from_dict(data, name=path.stem)


def load_faults(name: str) -> FaultSchedule:
    """Return a fault schedule from a YAML file (see config/faults/); '' is no fault."""
    if not name:
        return FaultSchedule()
    path, data = _load_mapping(name, "a mapping with a list 'faults'")
    return FaultSchedule.from_dict(data, name=path.stem)


def _load_mapping(name: str, expected: str) -> tuple[Path, dict]:
    """Return the YAML mapping in ``name``: a path, or a file under the package's ``config/``."""
    path = Path(name)
    if not path.is_file() and not path.is_absolute():
        path = config_path(name)
    with open(path, encoding='utf-8') as fh:
        data = yaml.safe_load(fh) or {}
    if not isinstance(data, dict):
        raise ValueError(f'{path}: expected {expected}')
    return path, data
