# SPDX-License-Identifier: Apache-2.0
"""What stops the machine: the supervisor, input plausibility, the valve and loop watchdogs.

The controller's states and latch rule (:mod:`.supervisor`), the input rules and the
valve watchdog (:mod:`.monitor`), the control loop's watchdog and late-tick rule
(:mod:`.loop_watchdog`), the phase lock of the tick (:mod:`.phase_lock`). Pure code, no
ROS. Imports :mod:`..model` and :mod:`..reference`.
"""
