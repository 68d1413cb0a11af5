# SPDX-License-Identifier: Apache-2.0
"""The control laws of the paper and their baseline.

Funnel, RBF networks, the joint observer, the backstepping controllers C1-C3, the
PID baseline, the gain rule and the factory. Imports :mod:`..model` and
:mod:`..reference`.
"""
