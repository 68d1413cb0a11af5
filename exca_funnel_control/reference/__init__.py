# SPDX-License-Identifier: Apache-2.0
"""Reference trajectories: the leveling pass and the streamed trajectory.

Imports :mod:`..model` only.
"""
