"""Backends that run a scenario: the vectorised team simulator and stepped RobotNodes."""
