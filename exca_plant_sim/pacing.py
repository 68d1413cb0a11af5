# SPDX-License-Identifier: Apache-2.0
"""Pacing of the simulation on the wall clock, at a real-time factor.

The simulated time due at wall time :math:`w` is
:math:`t_0 + (w - w_0) f` for the factor :math:`f` and the anchor :math:`(t_0, w_0)`.
When the simulation is behind by more than ``max_catch_up_s`` (a loaded machine, a
stall of the process), it does not run the whole backlog in one go: the anchor moves
to now, one period is run, and the factor reached drops below the one asked. The
simulated time not run is returned, so a plant whose stamps follow the system clock
can leave a gap in them instead of running late.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class Pacer:
    """The simulated time due on the wall clock (``now`` in seconds, monotonic)."""

    realtime_factor: float
    period_s: float
    max_catch_up_s: float
    sim_anchor_s: float = 0.0
    wall_anchor_s: float = 0.0

    def due(self, sim_s: float, now: float) -> tuple[float, float]:
        """Return (simulated time to run up to, simulated time skipped) at ``now``.

        ``sim_s`` is the simulated time reached so far.
        """
        target = self.sim_anchor_s + (now - self.wall_anchor_s) * self.realtime_factor
        if target - sim_s <= self.max_catch_up_s:
            return target, 0.0
        self.sim_anchor_s, self.wall_anchor_s = sim_s, now
        return sim_s + self.period_s, target - sim_s - self.period_s
