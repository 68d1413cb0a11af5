# SPDX-License-Identifier: Apache-2.0
"""The control laws of the paper and their baseline.

Funnel, RBF networks, the joint observer, the backstepping controllers C1-C3, the
PID baseline, what the controllers share (``common``: the input check, C1's e1
funnel for the statistics), the gain rule and the factory. Imports :mod:`..model` and
:mod:`..reference`.
"""
