"""Closed loop: the drive runner, its metrics and reports."""
