# SPDX-License-Identifier: Apache-2.0
"""Evaluation: the ``exca_eval`` CLI and everything it runs.

The closed loop, metrics, reports, campaigns, commissioning, the bench and the demo.
Imports every other layer; nothing imports it.
"""
