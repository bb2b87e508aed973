"""Calibration against real driving data: readers, approach episodes, closed-form and closed-loop fits.

Layer: below :mod:`mpc_acc.closedloop` (it drives the controllers behind a
recorded leader) and above :mod:`mpc_acc.tools` and the CLI.
"""
