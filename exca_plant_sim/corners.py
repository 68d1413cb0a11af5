# SPDX-License-Identifier: Apache-2.0
"""Named plants: a deviation, effects, sensors, a bridge and a payload, as one value.

:class:`PlantSpec` is everything that makes a simulated machine differ from the
controller's model, in one frozen value that a closed loop (``closed_loop.evaluate(...,
plant=spec)``), a campaign and the CLI (``exca_eval run --plant NAME``) take. The named
corner plants live as data in ``config/plants/corners.yaml`` (the file's header says
what each key means); :func:`load_plant` builds one by name, :func:`plant_names` lists
them.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml

from exca_funnel_control.model.params import PlantDeviation
from exca_plant_sim.bridge import BridgeSettings
from exca_plant_sim.effects import PlantEffects
from exca_plant_sim.sensors import SensorSettings

#: the corner plants' file, under the package's config/
CORNERS_FILE = 'plants/corners.yaml'
_KEYS = {'description', 'deviation', 'effects', 'sensors', 'bridge', 'payload_kg'}


@dataclass(frozen=True)
class PlantSpec:
    """A simulated machine: how it differs from the controller's model.

    ``sensors`` is used as given, except that with a ``bridge`` its rate is the bridge's.
    ``payload_kg`` sits in the bucket from t = 0 (the start state holds it).
    """

    name: str = 'custom'
    description: str = ''
    deviation: PlantDeviation = field(default_factory=PlantDeviation)
    effects: PlantEffects = field(default_factory=PlantEffects)
    sensors: SensorSettings = field(default_factory=SensorSettings)
    bridge: BridgeSettings | None = None
    payload_kg: float = 0.0

    def __post_init__(self) -> None:
        if not (self.payload_kg >= 0.0 and self.payload_kg < 1.0e4):
            raise ValueError(f'payload_kg = {self.payload_kg!r}: must be in [0, 1e4) kg')
        if self.bridge is not None and self.sensors.rate_hz != self.bridge.rate_hz:
            object.__setattr__(self, 'sensors',
                               dataclasses.replace(self.sensors, rate_hz=self.bridge.rate_hz))

    def with_sensors(self, **changes: Any) -> "PlantSpec":
        """Return this plant with sensor settings changed (e.g. ``noise=False``)."""
        return dataclasses.replace(self, sensors=dataclasses.replace(self.sensors, **changes))

    def summary(self) -> dict[str, Any]:
        """Return the plant as JSON-ready data (the fields that differ from the defaults)."""
        def changed(obj: Any, base: Any) -> dict[str, Any]:
            return {f.name: _jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)
                    if getattr(obj, f.name) != getattr(base, f.name)}
        return {'name': self.name, 'deviation': changed(self.deviation, PlantDeviation()),
                'effects': changed(self.effects, PlantEffects()),
                'sensors': changed(self.sensors, SensorSettings()),
                'bridge': None if self.bridge is None else dataclasses.asdict(self.bridge),
                'payload_kg': self.payload_kg}


def _jsonable(v: Any) -> Any:
    return list(v) if isinstance(v, tuple) else v


def _build(cls: type, data: Mapping[str, Any] | None, where: str) -> Any:
    data = dict(data or {})
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ValueError(f'{where}: unknown key(s) {unknown}; known: {sorted(names)}')
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})


def spec_from_dict(name: str, data: Mapping[str, Any] | None) -> PlantSpec:
    """Return a :class:`PlantSpec` from one entry of the corners file (keys in its header)."""
    data = dict(data or {})
    unknown = sorted(set(data) - _KEYS)
    if unknown:
        raise ValueError(f'plant {name!r}: unknown key(s) {unknown}; known: {sorted(_KEYS)}')
    bridge = data.get('bridge')
    return PlantSpec(
        name=name, description=str(data.get('description', '')),
        deviation=_build(PlantDeviation, data.get('deviation'), f'plant {name!r}: deviation'),
        effects=_build(PlantEffects, data.get('effects'), f'plant {name!r}: effects'),
        sensors=_build(SensorSettings, data.get('sensors'), f'plant {name!r}: sensors'),
        bridge=None if bridge is None else _build(BridgeSettings, bridge,
                                                  f'plant {name!r}: bridge'),
        payload_kg=float(data.get('payload_kg', 0.0)))


def _corners_path(path: str | Path | None) -> Path:
    if path is not None:
        return Path(path)
    from exca_funnel_control.model.resources import config_path
    return Path(config_path(CORNERS_FILE))


def load_plants(path: str | Path | None = None) -> dict[str, PlantSpec]:
    """Every plant of the corners file (default: the packaged ``config/plants/corners.yaml``)."""
    p = _corners_path(path)
    with open(p, encoding='utf-8') as fh:
        doc = yaml.safe_load(fh)
    if not isinstance(doc, dict) or not isinstance(doc.get('plants'), dict):
        raise ValueError(f"{p}: expected a mapping 'plants: {{NAME: {{...}}}}'")
    return {str(k): spec_from_dict(str(k), v) for k, v in doc['plants'].items()}


def plant_names(path: str | Path | None = None) -> list[str]:
    """Return the names of the corner plants, in file order."""
    return list(load_plants(path))


def load_plant(name: str, path: str | Path | None = None) -> PlantSpec:
    """Return the corner plant ``name`` (ValueError listing the names if there is none).

    ``name`` may also be ``FILE:NAME``: plant NAME of another file in the corners file's
    format (a user's own plants, e.g. variants of the bench emulator).
    """
    if path is None and ':' in name:
        file, _, inner = name.rpartition(':')
        if not Path(file).is_file():
            raise ValueError(f'plant = {name!r}: {file!r} is not a file')
        path, name = file, inner
    plants = load_plants(path)
    if name not in plants:
        raise ValueError(f'plant = {name!r}: must be one of {sorted(plants)}')
    return plants[name]


def corners_markdown(path: str | Path | None = None) -> str:
    """Return the corner plants as the markdown table of docs/campaign.md.

    Name, description and what each changes (deviation, effects, sensors, bridge, payload).
    """
    lines = ['| plant | what it is | changes |', '|---|---|---|']
    for name, spec in load_plants(path).items():
        d = spec.summary()
        parts = []
        for key in ('deviation', 'effects', 'sensors'):
            if d[key]:
                parts.append(f'{key}: ' + ', '.join(f'{k}={_short(v)}' for k, v in d[key].items()))
        if d['bridge']:
            parts.append(f"bridge: {d['bridge']['rate_hz']:g} Hz")
        if d['payload_kg']:
            parts.append(f"payload {d['payload_kg']:g} kg")
        lines.append(f"| `{name}` | {spec.description} | {'; '.join(parts) or '-'} |")
    return '\n'.join(lines) + '\n'


def _short(v: Any) -> str:
    if isinstance(v, list):
        return '[' + ', '.join(_short(x) for x in v) + ']'
    return f'{v:g}' if isinstance(v, float) else str(v)
