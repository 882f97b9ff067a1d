"""Valve scheduling and MPC for on/off valves on the pam_casadi model (not yet built)."""
