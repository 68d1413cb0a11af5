# SPDX-License-Identifier: Apache-2.0
"""The machine model: what the excavator is.

Parameters, kinematics, rigid-body dynamics (Pinocchio), hydraulics, the package's
files, the values every layer exchanges (:mod:`.types`), and the one numba compiler of
the controllers and the plant (:mod:`.jit`). Imports nothing else of the package.
"""
