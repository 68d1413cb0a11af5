# SPDX-License-Identifier: Apache-2.0
"""The node harness now lives in the installed package (exca_funnel_control.testing).

This name stays for the test modules that import it from here.
"""
from exca_funnel_control.testing.harness import SimClockDriver

__all__ = ['SimClockDriver']
