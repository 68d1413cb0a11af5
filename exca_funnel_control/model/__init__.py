# SPDX-License-Identifier: Apache-2.0
"""The machine model: what the excavator is.

Parameters, kinematics, rigid-body dynamics (Pinocchio), hydraulics, the package's
files, and the values every layer exchanges (:mod:`.types`). Imports nothing else of
the package.
"""
