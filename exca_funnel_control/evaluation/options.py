# SPDX-License-Identifier: Apache-2.0
"""Checks of the options that several ``exca_eval`` subcommands share."""

from __future__ import annotations

import math


def check_duration(duration_s: float) -> None:
    """Raise ValueError unless ``--duration`` is a finite number of seconds > 0."""
    if not (math.isfinite(duration_s) and duration_s > 0.0):
        raise ValueError(f"--duration = {duration_s!r}: must be a finite number of seconds > 0")


def parse_controllers(text: str) -> list[str]:
    """The names of a ``--controllers`` list (``C1,C3``); ValueError for an unknown or repeated one."""
    from exca_funnel_control.control.factory import CONTROLLERS
    names = [c.strip() for c in text.split(",") if c.strip()]
    bad = [c for c in names if c not in CONTROLLERS]
    if not names or bad:
        raise ValueError(f"--controllers = {text!r}: {'unknown ' + ', '.join(bad) if bad else 'empty'}"
                         f"; give a comma-separated list of {', '.join(CONTROLLERS)}")
    if len(set(names)) != len(names):
        raise ValueError(f"--controllers = {text!r}: a controller is listed twice")
    return names
