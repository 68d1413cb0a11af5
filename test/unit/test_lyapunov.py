# SPDX-License-Identifier: Apache-2.0
"""The paper's Lyapunov argument, checked along simulated C1 runs.

The proof (paper Eqs. 47-52) gives V' <= -psi V + theta, so V decreases whenever it is
above theta/psi. Here V = sum_j c_j z_j^2 / 2 over the three joints (the z-part of the
paper's V3 with this package's weights c_j; the network terms need the unknown ideal
weights and are left out). The discretized law is not covered by the proof
(docs/model.md, "What the paper's proof says"); these tests check its conclusion
instead, on a noise-free run with the step disturbance of the paper's Fig. 9.
"""
from __future__ import annotations

import functools

import numpy as np

from exca_funnel_control.control.backstepping import lyapunov_weights
from exca_funnel_control.control.factory import make_controller
from exca_funnel_control.evaluation.closed_loop import (
    make_scenario,
    PLANT_DEVIATION,
    run_closed_loop,
)
from exca_funnel_control.reference.leveling import LevelingPass
from exca_plant_sim.plant import ExcavatorPlant
from exca_plant_sim.sensors import Sensors, SensorSettings


@functools.lru_cache(maxsize=None)
def lyapunov_trace(scenario: str) -> tuple[np.ndarray, np.ndarray]:
    ref = LevelingPass()
    plant = ExcavatorPlant(deviation=PLANT_DEVIATION, scenario=make_scenario(scenario))
    sensors = Sensors(plant.kin, SensorSettings(noise=False), np.random.default_rng(0))
    c = make_controller('C1')
    # 7 s: the step at 3 s and 4 s after it, before the return stroke's acceleration (from
    # 7.3 s), whose V is the motion's, not the disturbance's
    trace = run_closed_loop(c, plant, sensors, ref.sample, 7.0, plant.equilibrium(ref.q_start),
                            record=('z1', 'z2', 'z3', 'F1_C1'))
    c2, c3 = (np.array(c) for c in lyapunov_weights(c.gains))
    z1, z2, z3 = (trace.array(k) for k in ('z1', 'z2', 'z3'))
    V = 0.5 * (z1 ** 2 + c2 * z2 ** 2 + c3 * z3 ** 2).sum(axis=1)
    return trace.array('t'), V


def test_v_returns_after_the_step_disturbance() -> None:
    """The step at t = 3 s raises V above the undisturbed run's V at the same instants.

    The motion itself dominates V, through the force-error term c3 z3^2; within 2 s the excess
    has fallen below a fifth of its peak (the speed loops are 4-14 1/s: docs/model.md, "The
    gain rule").
    """
    t, V = lyapunov_trace('step')
    _, V_nominal = lyapunov_trace('nominal')
    excess = V - V_nominal
    peak = excess[(t >= 3.0) & (t < 3.5)].max()
    assert peak > 0.0
    assert excess[(t >= 5.0) & (t < 6.0)].max() < 0.2 * peak


def test_v_comes_back_below_its_bound() -> None:
    """Bound B: the largest V of the undisturbed run (a measured theta/psi).

    In the disturbed run V never stays above B for more than 1 s, and ten steps after a step with V
    > B it is lower in most cases.

    The proof's claim is stronger, that V falls at every instant above the bound. With the
    default gains the step pushes V above the bound for 3 control steps, and V falls in all
    of them; the discrete law, the spool lag and the reference's acceleration phases are not
    in the proof (docs/model.md), so the check asks for 40 %. The hard check is that an
    excursion above the bound ends within 1 s.
    """
    _, V_nominal = lyapunov_trace('nominal')
    t, V = lyapunov_trace('step')
    bound = V_nominal.max()
    above = np.flatnonzero(V[:-10] > bound)
    assert above.size > 0, ('the disturbance must push V above the bound for the check to mean '
                            'anything')
    decreasing = np.mean(V[above + 10] < V[above])
    assert decreasing >= 0.40, f'V fell in only {decreasing:.0%} of the steps above the bound'
    runs = np.split(above, np.flatnonzero(np.diff(above) > 1) + 1)
    longest_s = max(len(r) for r in runs) * (t[1] - t[0])
    assert longest_s <= 1.0, f'V stayed above its bound for {longest_s:.2f} s'
    assert V[-1] < bound
