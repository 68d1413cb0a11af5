# SPDX-License-Identifier: Apache-2.0
"""The compiled plant kernels against their own source run as plain Python.

exca_plant_sim/kernels.py is compiled by numba; with ``NUMBA_DISABLE_JIT=1`` the same
source runs uncompiled, the readable reference. The inputs of every kernel call are
recorded from short closed loops (a P law on the true angles, the joints driven into
their end stops at the end) of the default plant, of corner plants with each effect of
config/plants/corners.yaml and of a plant with the exact kinematics; a subprocess with
numba off replays them and the two results must agree within 1e-12 relative. (The
compiled plant against the plain numpy plant, ``_reference_step``, is
test_plant_speed.py's.)
"""
from __future__ import annotations

import math
import os
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest

from exca_funnel_control.model.params import load_machine
from exca_plant_sim import kernels
from exca_plant_sim.corners import load_plants
from exca_plant_sim.plant import ExcavatorPlant, PlantSettings
from exca_plant_sim.scenario import PayloadEvent, Scenario, TorqueStep

REPO = Path(__file__).resolve().parents[2]
Q0 = np.array([0.3, -1.2, -1.0])
SIGN = np.array([1.0, -1.0, -1.0])     # +V raises the boom, crowds the arm, curls the bucket
#: the corner plants whose effects run in kernels.hydraulics_effects, one branch each
#: (air, edge gains and asymmetric deadband, second-order rate-limited spool, rated flow,
#: LuGre, pump), and two whose effects are parameters of the default kernel
CORNERS = ('nominal', 'entrained_air', 'skewed_valve', 'second_order_spool',
           'flow_limited', 'sticky', 'pump_limited', 'slow_spool', 'emulator_hard')
KERNELS = ('hydraulics', 'hydraulics_effects', 'integrate', 'stop_step')
EVERY = 8          # every eighth call of each kernel is recorded

#: per kernel, the argument positions that hold a plant's fixed data (stored once)
FIXED = {'hydraulics': (3, 4, 5, 6), 'hydraulics_effects': (4, 5, 6, 8, 9),
         'integrate': (), 'stop_step': (5,)}

#: run in a subprocess with NUMBA_DISABLE_JIT=1: replay the recorded calls uncompiled
REPLAY = """
import sys
import numpy as np
from exca_plant_sim import kernels
assert not hasattr(kernels.hydraulics, 'py_func'), 'numba is not off'
rec = dict(np.load(sys.argv[1]))
out = {}
for name in ('hydraulics', 'hydraulics_effects', 'integrate', 'stop_step'):
    n_args = int(rec[f'{name}/n_args'])
    cols = [rec[f'{name}/arg{j}'] for j in range(n_args)]
    results, after = [], [[] for _ in range(n_args)]
    for c in range(len(cols[0])):
        args = []
        for j in range(n_args):
            v = cols[j][c]
            if rec[f'{name}/fixed{j}'].item():
                v = rec[f'fixed/{int(v)}']
            args.append(v.copy() if v.ndim else v.item())
        results.append(getattr(kernels, name)(*args))
        for j, a in enumerate(args):
            after[j].append(a if isinstance(a, np.ndarray) else np.nan)
    out[f'{name}/result'] = np.array(results, dtype=float)
    for j in range(n_args):
        if not rec[f'{name}/fixed{j}'].item() and cols[j][0].ndim:
            out[f'{name}/out{j}'] = np.array(after[j], dtype=float)
np.savez(sys.argv[2], **out)
"""


def _plants() -> list[tuple[str, ExcavatorPlant]]:
    scenario = Scenario(torque_steps=[TorqueStep(0.105, (1500.0, 300.0, 50.0), 0.2)],
                        payloads=[PayloadEvent(40.0, t_s=0.2)])
    machine, specs = load_machine(), load_plants()
    out = [(name, ExcavatorPlant(machine, specs[name].deviation, scenario,
                                 effects=specs[name].effects)) for name in CORNERS]
    out.append(('exact_kinematics', ExcavatorPlant(
        machine, scenario=scenario, settings=PlantSettings(tabulated_kinematics=False))))
    return out


def _record(monkeypatch: pytest.MonkeyPatch,
            plants: list[tuple[str, ExcavatorPlant]]) -> tuple[dict, dict]:
    """Every kernel call of the closed loops.

    The inputs (``name/argj`` stacked over the calls; a plant's fixed data as an index into
    ``fixed/k``) and the compiled results (``name/result``, ``name/outj`` the array arguments after
    the call).
    """
    calls: dict[str, list] = {name: [] for name in KERNELS}
    seen: dict[str, list] = {name: [] for name in KERNELS}
    fixed: dict[int, int] = {}
    fixed_arrays: list[np.ndarray] = []
    for name in KERNELS:
        compiled = getattr(kernels, name)

        def wrapper(*args, _f=compiled, _name=name):
            if len(seen[_name]) % EVERY:             # an eighth of the calls is plenty
                seen[_name].append(None)
                return _f(*args)
            seen[_name].append(None)
            before = []
            for j, a in enumerate(args):
                if j in FIXED[_name]:
                    if id(a) not in fixed:
                        fixed[id(a)] = len(fixed_arrays)
                        fixed_arrays.append(np.array(a))
                    before.append(fixed[id(a)])
                else:
                    before.append(np.array(a) if isinstance(a, np.ndarray) else a)
            res = _f(*args)
            calls[_name].append((before, [np.array(a) if isinstance(a, np.ndarray)
                                          and j not in FIXED[_name] else None
                                          for j, a in enumerate(args)], res))
            return res
        monkeypatch.setattr(kernels, name, wrapper)
    for _, plant in plants:
        x = plant.equilibrium(Q0)
        for k in range(30):                         # 0.3 s tracking, the events inside
            t = 0.01 * k
            ref = Q0 + np.array([0.2, 0.3, 0.4]) * math.sin(4.0 * t)
            u = np.clip(8.0 * SIGN * (ref - x[0:3]), -10.0, 10.0)
            x = plant.step(t, x, u, 0.01)
        start = plant.kin.q_lower + 0.003            # then into the lower end stops
        x = plant.equilibrium(start)
        for k in range(8):
            x = plant.step(0.3 + 0.01 * k, x, -10.0 * SIGN, 0.01)
    monkeypatch.undo()
    inputs: dict[str, np.ndarray] = {f'fixed/{k}': a for k, a in enumerate(fixed_arrays)}
    compiled_out: dict[str, np.ndarray] = {}
    for name, rows in calls.items():
        n_args = len(rows[0][0])
        inputs[f'{name}/n_args'] = np.array(n_args)
        for j in range(n_args):
            inputs[f'{name}/fixed{j}'] = np.array(j in FIXED[name])
            inputs[f'{name}/arg{j}'] = np.array([r[0][j] for r in rows])
            if j not in FIXED[name] and isinstance(rows[0][1][j], np.ndarray):
                compiled_out[f'{name}/out{j}'] = np.array([r[1][j] for r in rows], dtype=float)
        compiled_out[f'{name}/result'] = np.array([r[2] for r in rows], dtype=float)
    return inputs, compiled_out


@pytest.fixture(scope='module')
def plants() -> list[tuple[str, ExcavatorPlant]]:
    return _plants()


@pytest.fixture(scope='module')
def recorded(tmp_path_factory: pytest.TempPathFactory,
             plants: list[tuple[str, ExcavatorPlant]]) -> tuple[dict, dict]:
    if not hasattr(kernels.hydraulics, 'py_func'):
        pytest.skip('numba is off in this process (NUMBA_DISABLE_JIT)')
    inputs, compiled = _record(pytest.MonkeyPatch(), plants)
    folder = tmp_path_factory.mktemp('kernels')
    np.savez(folder / 'in.npz', **inputs)
    env = dict(os.environ, NUMBA_DISABLE_JIT='1',
               PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get('PYTHONPATH', '')]))
    subprocess.run([sys.executable, '-c', REPLAY, str(folder / 'in.npz'),
                    str(folder / 'out.npz')], cwd=REPO, env=env, check=True, timeout=120)
    plain = np.load(folder / 'out.npz')
    return compiled, {k: plain[k] for k in plain.files}


def test_the_loops_call_every_kernel_and_branch(recorded: tuple[dict, dict]) -> None:
    rec, _ = recorded
    counts = {n: len(rec[f'{n}/result']) for n in KERNELS}
    assert all(counts[n] > 50 for n in KERNELS), counts
    # the effects' states moved (spool speeds, bristles, supply) and stops were hit
    aux = rec['hydraulics_effects/out1']
    assert np.abs(aux[:, 0:3]).max() > 1.0 and np.abs(aux[:, 3:6]).max() > 0.0
    assert aux[:, 6].min() < aux[:, 6].max()
    for name in ('hydraulics', 'hydraulics_effects'):
        assert set(rec[f'{name}/result'].tolist()) == {0.0, 1.0}, name


def test_compiled_kernels_equal_their_uncompiled_source(recorded: tuple[dict, dict]) -> None:
    """Every recorded call: the result and every array argument after it, compiled and plain.

    Within 1e-12 relative (0 exactly where the plain value is 0).
    """
    rec, plain = recorded
    compared = worst = 0
    for key, ref in plain.items():
        got = rec[key]
        assert got.shape == ref.shape, key
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=0.0, err_msg=key)
        nz = ref != 0.0
        if nz.any():
            worst = max(worst, float(np.max(np.abs(got[nz] - ref[nz]) / np.abs(ref[nz]))))
        compared += 1
    assert compared == 3 + 5 + 3 + 5       # every result, every array argument after it
    assert worst <= 1e-12


def test_warm_up_compiles_every_signature_the_plant_uses(
        plants: list[tuple[str, ExcavatorPlant]]) -> None:
    """After a plant has run, no kernel holds a second compiled signature.

    The warm-up types are the plant's, so no step compiles.
    """
    if not hasattr(kernels.hydraulics, 'py_func'):
        pytest.skip('numba is off in this process (NUMBA_DISABLE_JIT)')
    for _, plant in plants:
        x = plant.equilibrium(Q0)
        plant.step(0.0, x, np.array([3.0, -3.0, 3.0]), 0.01)
        plant.step(0.01, plant.equilibrium(plant.kin.q_lower + 1e-4), -10.0 * SIGN, 0.01)
    for name in KERNELS:
        assert len(getattr(kernels, name).signatures) == 1, name
    assert kernels.first_warm_up_s() is not None and kernels.warm_up() == 0.0


@pytest.mark.parametrize('i', [0, 1, 2])
def test_compiled_table_equals_the_kinematics_table(i: int) -> None:
    """kernels.table_length_and_arm gives the numbers of the table's own evaluator, bit for bit.

    On CylinderKinematics.hermite_table: in the cells, on the knots and past both ends (linear),
    and for a NaN angle (a NaN length, the first knot's arm).
    """
    plant = ExcavatorPlant(load_machine())
    cells, ends = plant.kin.hermite_table(i)
    q_first, q_last = plant.kin.table_limits(i)
    qs = np.concatenate([np.linspace(q_first - 0.3, q_last + 0.3, 2001),
                         q_first + (q_last - q_first) * np.arange(len(cells) + 1) / len(cells)])
    for q in qs.tolist():
        assert kernels.table_length_and_arm(q, cells, ends) == plant.kin.length_and_arm(i, q)
    length, arm = kernels.table_length_and_arm(math.nan, cells, ends)
    assert math.isnan(length) and arm == plant.kin.length_and_arm(i, math.nan)[1]
