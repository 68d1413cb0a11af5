# SPDX-License-Identifier: Apache-2.0
"""The compiled controller kernels against their own source run as plain Python.

The per-step arithmetic of C1, C2, C3 and PID is compiled by numba
(exca_funnel_control/model/jit.py's ``compiled``); with ``NUMBA_DISABLE_JIT=1`` the same
source runs uncompiled, the readable reference. Every call of the step's kernels is recorded from
short closed loops on the evaluation plant: C1, C2, C3 and PID with their defaults, and
C1 (and C3) with each non-default branch of ``BacksteppingGains``; the joint loops are
also called with the recorded angles pushed outside the funnels (the breach and clip
branches of the transform). A subprocess with numba off replays the calls, and the
results must agree within 1e-12 relative. (The controllers against the law written from
the readable pieces are test_backstepping_reference.py's.)
"""
from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest

from exca_funnel_control.control import backstepping, kernels, nominal, observer, pid, rbf
from exca_funnel_control.evaluation.closed_loop import evaluate

REPO = Path(__file__).resolve().parents[2]
DURATION_S = 0.2
#: (controller, gains overrides): every controller, and every non-default gain branch
RUNS = [('C1', {}), ('C2', {}), ('C3', {}), ('PID', {}),
        ('C1', {'nn_mode': 'full'}), ('C3', {'nn_mode': 'full'}),
        ('C1', {'alpha2_dot': 'filter'}), ('C1', {'observer_input': 'model'}),
        ('C1', {'decentralized': False}), ('C1', {'schedule_gains': False}),
        ('C1', {'adapt': False}), ('C1', {'deadband_compensation': False}),
        ('C1', {'cross_term_3': (0.0, 0.5, 1.0)}), ('C1', {'cavitation_weight_floor': 0.0})]
#: kernel name -> the module whose global the controllers call
MODULES = {'joints12': backstepping, 'joints3': backstepping, 'evaluate_bank': rbf,
           'adapt_bank': rbf, 'observer_step': observer, 'pid_joints': pid,
           'terms_joints': nominal, 'h3_joints': nominal, 'table_joints': nominal}

#: run in a subprocess with NUMBA_DISABLE_JIT=1: replay the recorded calls uncompiled
REPLAY = """
import pickle, sys
import numpy as np
from exca_funnel_control.control import kernels
assert not hasattr(kernels.joints12, 'py_func'), 'numba is not off'
calls = pickle.load(open(sys.argv[1], 'rb'))
out = []
for name, args, _ in calls:
    args = [a.copy() if isinstance(a, np.ndarray) else a for a in args]
    res = kernels.KERNELS[name](*args)
    out.append((res, [a for a in args if isinstance(a, np.ndarray)]))
pickle.dump(out, open(sys.argv[2], 'wb'))
"""


def _copy(args: tuple) -> list:
    return [a.copy() if isinstance(a, np.ndarray) else a for a in args]


def _record(monkeypatch: pytest.MonkeyPatch) -> list[tuple[str, list, tuple]]:
    """Record every kernel call of the runs.

    Each is (name, the arguments before, (result, the array arguments after)); each
    joint-loop call also once with the state far off (outside the funnels), each
    adaptation once with a strong excitation (the norm projection).
    """
    calls: list[tuple[str, list, tuple]] = []

    def run(name: str, f, args: tuple):
        before = _copy(args)
        res = f(*args)
        calls.append((name, before, (res, [a.copy() for a in args
                                           if isinstance(a, np.ndarray)])))
        return res

    for name, module in MODULES.items():
        f = kernels.KERNELS[name]

        def wrapper(*args, _f=f, _name=name):
            if _name in ('joints12', 'joints3'):       # outside the funnels: breach, clip
                shifted = list(_copy(args))
                if _name == 'joints12':               # 0.5 rad, 6 rad/s off
                    shifted[0] = tuple(v + 0.5 for v in shifted[0])
                    shifted[1] = tuple(v - 6.0 for v in shifted[1])
                else:                                  # 300 kN off
                    shifted[0] = tuple(v + 300.0 for v in shifted[0])
                run(_name, _f, tuple(shifted))
            if _name == 'adapt_bank':                 # strong excitation: the projection
                shifted = list(_copy(args))
                shifted[3] = shifted[3] * 1e4
                shifted[3][0] = shifted[3][3] = 0.0    # and networks that only leak
                run(_name, _f, tuple(shifted))
            return run(_name, _f, args)
        monkeypatch.setattr(module, name, wrapper)
    for controller, gains in RUNS:
        evaluate(controller, 'sandbag', 0, DURATION_S, gains_overrides=gains or None)
    monkeypatch.undo()
    return calls


@pytest.fixture(scope='module')
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[list, list]:
    if not hasattr(kernels.joints12, 'py_func'):
        pytest.skip('numba is off in this process (NUMBA_DISABLE_JIT)')
    import pickle
    calls = _record(pytest.MonkeyPatch())
    folder = tmp_path_factory.mktemp('control_kernels')
    with open(folder / 'in.pkl', 'wb') as f:
        pickle.dump([(n, a, None) for n, a, _ in calls], f)
    env = dict(os.environ, NUMBA_DISABLE_JIT='1',
               PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get('PYTHONPATH', '')]))
    subprocess.run([sys.executable, '-c', REPLAY, str(folder / 'in.pkl'),
                    str(folder / 'out.pkl')], cwd=REPO, env=env, check=True, timeout=120)
    with open(folder / 'out.pkl', 'rb') as f:
        plain = pickle.load(f)
    return calls, plain


def test_the_runs_call_every_kernel_and_branch(recorded: tuple[list, list]) -> None:
    calls, _ = recorded
    names = [c[0] for c in calls]
    assert {n: names.count(n) >= 20 for n in MODULES} == dict.fromkeys(MODULES, True)
    # funnel (C1, C2) and no funnel (C3), and every breach flag both ways
    laws = {(c[1][11], c[1][12]) for c in calls if c[0] == 'joints12'}
    assert laws == {(True, True), (False, True), (True, False)}
    out12 = np.array([c[2][1][-1] for c in calls if c[0] == 'joints12' and c[1][11]])
    out3 = np.array([c[2][1][-1] for c in calls if c[0] == 'joints3' and c[1][10]])
    for flags in (out12[:, backstepping.R_B1], out12[:, backstepping.R_B2],
                  out3[:, backstepping.R_B3]):
        assert set(flags.ravel().tolist()) == {0.0, 1.0}
    # restarts (the funnels opened) and steps without
    assert {c[1][8] for c in calls if c[0] == 'joints12'} == {True, False}
    # the networks' norm projection acted, and some networks only leaked
    adapt = [c for c in calls if c[0] == 'adapt_bank']
    rz = np.array([c[1][3] for c in adapt])
    assert np.any(rz == 0.0) and np.any(rz != 0.0)
    norms = np.array([np.linalg.norm(c[2][1][0], axis=1) / c[1][9] for c in adapt])
    assert np.any(np.abs(norms - 1.0) < 1e-12) and np.any(norms < 0.5)
    # the cavitation ramp (a floor below 1) and both valve directions in H3
    h3 = [c for c in calls if c[0] == 'h3_joints']
    assert {c[1][9] for c in h3} == {0.0, 1.0}
    assert {b for c in h3 for b in c[1][0]} == {True, False}


def _flat(res: object, arrays: list) -> list[np.ndarray]:
    head = [] if res is None else [np.atleast_1d(np.asarray(res, dtype=float))]
    return head + [np.asarray(a, dtype=float) for a in arrays]


def test_compiled_kernels_equal_their_uncompiled_source(recorded: tuple[list, list]) -> None:
    """Hold compiled and plain within 1e-12 relative on every recorded call.

    Compared: the result and every array argument after the call (0 exactly where the
    plain value is 0).
    """
    calls, plain = recorded
    assert len(plain) == len(calls)
    got: dict[str, list[np.ndarray]] = {n: [] for n in MODULES}
    ref: dict[str, list[np.ndarray]] = {n: [] for n in MODULES}
    for (name, _, (res, arrays)), (res_p, arrays_p) in zip(calls, plain):
        g, r = _flat(res, arrays), _flat(res_p, arrays_p)
        assert [a.shape for a in g] == [a.shape for a in r], name
        got[name] += [a.ravel() for a in g]
        ref[name] += [a.ravel() for a in r]
    worst = 0.0
    for name in MODULES:
        g, r = np.concatenate(got[name]), np.concatenate(ref[name])
        np.testing.assert_allclose(g, r, rtol=1e-12, atol=0.0, err_msg=name)
        nz = r != 0.0
        worst = max(worst, float(np.max(np.abs(g[nz] - r[nz]) / np.abs(r[nz]))))
    assert worst <= 1e-12


def test_warm_up_compiles_every_signature_the_controllers_use(
        recorded: tuple[list, list]) -> None:
    """Hold one compiled signature per kernel after every controller has run.

    The warm-up's types are the controllers', so no step compiles.
    """
    kernels.warm_up()
    for name, f in kernels.KERNELS.items():
        assert len(f.signatures) == 1, (name, f.signatures)
    assert kernels.first_warm_up_s() is not None and kernels.warm_up() == 0.0
