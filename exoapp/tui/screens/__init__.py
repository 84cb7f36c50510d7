"""Screens of the operator console: set-up, calibration, session, summary, help, confirm."""
