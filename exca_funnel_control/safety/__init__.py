# SPDX-License-Identifier: Apache-2.0
"""What stops the machine: input plausibility, the valve watchdog, the phase lock.

Pure code, no ROS. Imports :mod:`..model` and :mod:`..reference`.
"""
